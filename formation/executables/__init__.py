"""A store of whole executables, looked up without tracing: a warm start of the
PettingZoo adapter loads its ``reset`` and ``step`` programs, and a warm sweep
its chunk program, without tracing or lowering them (``docs/performance.md``,
"Compile time").

Promises:

* :mod:`formation.executables.key`: the key, everything that decides a
  program (source, versions, machine, every JAX option, the static
  configuration by value, the arguments' avals), computed without tracing.
* :mod:`formation.executables.store`: where the store is and its switches,
  its entries (which name JAX's own persistent-cache entries: it never
  serializes an executable) and :class:`Program`, a jitted function that
  calls its loaded executable where there is one.
* The names below are importable from here.
"""

from formation.executables.key import Unkeyable, program_key, source_digest, static_digest, tree_digest
from formation.executables.store import ENV_VAR, SUBDIR, Program, load, save, store_dir

__all__ = ["ENV_VAR", "SUBDIR", "Program", "Unkeyable", "load", "program_key", "save", "source_digest", "static_digest", "store_dir", "tree_digest"]
