"""The executable store's key (:func:`program_key`): everything that decides a
program, computed without tracing it (:mod:`formation.executables`).

Promises:

* The key, a SHA-256, holds:

  - a hash of every file of the ``formation`` package (names and bytes,
    computed once per process: about 10 ms), since the traced functions are
    the package's code;
  - Python's, NumPy's, ml_dtypes', jax's and jaxlib's versions, the machine
    and its CPU (model name and flags: XLA:CPU compiles for the host's
    features);
  - the backend's platform, platform version, device kinds and count, and
    the process count;
  - ``XLA_FLAGS``, ``LIBTPU_INIT_ARGS`` and every ``JAX_*`` environment
    variable that is not a JAX config option's, and the current value of
    *every* JAX config option (x64, the default matmul precision, threefry
    partitionable, the default PRNG, dtype promotion, ... 133 of them on jax
    0.10: all, rather than a list that could miss one) but the four of
    :data:`CACHE_PLACEMENT_OPTIONS`, which say where and whether JAX's cache
    keeps an entry, not what is compiled, and :data:`CLIENT_OPTIONS` (the CPU
    client's dispatch thread). A config option's own variable
    (``JAX_ENABLE_X64``, ``JAX_COMPILATION_CACHE_DIR``, ...) is left out
    because JAX reads it into that option, whose value is in the key: so the
    CLI, where :mod:`formation.cache` sets the cache's variables before JAX's
    import, and the Python API, where it sets the same options by
    ``jax.config.update``, share their keys;
  - the program's name, its compiler options and donated arguments;
  - the static configuration the traced function closes over
    (:func:`static_digest`: every field of the frozen dataclasses, tuples,
    dicts, numbers by ``repr``, arrays by dtype, shape and bytes, functions
    by qualified name, defaults and closure; a value of a type it does not
    know turns the store off for that program instead of guessing), but the
    fields of :data:`MESSAGE_ONLY_FIELDS` (a scenario's ``source``, the path
    it was loaded from, only named in error messages: a scenario loaded by a
    relative and by an absolute path lowers to the same program, checked by
    ``tests/test_executable_key.py``, and shares its key);
  - every argument's pytree structure and aval (shape, dtype, weak type) and,
    for a JAX array, its sharding.

* A program's arguments that are outputs of another program of the same
  static configuration and source (the adapter step's packed state buffers
  are ``reset``'s) may stay out of its key: a loaded executable checks every
  argument's aval at each call, and one that does not match falls back to
  the jitted function (:class:`formation.executables.Program`).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import os
import platform
import sys
import warnings
from pathlib import Path

import jax
import numpy as np

#: Bumped whenever an entry's layout changes (part of every key and entry).
FORMAT = 1

#: JAX options that place JAX's persistent cache or decide which compiles it
#: keeps (never what a compile makes), left out of the key: the test suite keeps
#: every compile (minimum time 0) where the CLI keeps 0.2 s or more, and a moved
#: cache directory keeps its keys. (``jax_persistent_cache_enable_xla_caches``
#: stays in: it adds XLA's GPU caches to a compile's options.)
CACHE_PLACEMENT_OPTIONS = frozenset({
    "jax_compilation_cache_dir",
    "jax_compilation_cache_max_size",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_persistent_cache_min_entry_size_bytes",
})

#: JAX options read when a backend's client is made, not by a compile:
#: ``jax_cpu_enable_async_dispatch`` says which thread launches a CPU program
#: (:mod:`formation.env.dispatch`), and a program compiled in either mode is
#: the same executable (the same bits: ``tests/env/test_dispatch.py``).
CLIENT_OPTIONS = frozenset({"jax_cpu_enable_async_dispatch"})

#: Dataclass fields that no traced program reads (shown in messages only), by
#: the class's qualified name: left out of :func:`static_digest`.
MESSAGE_ONLY_FIELDS = {"formation.scenario.schema.Scenario": frozenset({"source"})}

_warned: set[str] = set()


def _warn_once(kind: str, message: str) -> None:
    if kind not in _warned:
        _warned.add(kind)
        warnings.warn(f"formation: executable store: {message}", stacklevel=3)


class Unkeyable(TypeError):
    """A static value of a type :func:`static_digest` does not know."""


def _feed(h, x) -> None:
    """Add ``x`` to hash ``h``, canonically (see :func:`static_digest`)."""
    t = type(x)
    name = f"{t.__module__}.{t.__qualname__}"
    if x is None or isinstance(x, (bool, int, float, complex, str, bytes)):
        h.update(f"{name}:{x!r};".encode())
    elif isinstance(x, enum.Enum):
        h.update(f"{name}.{x.name};".encode())
    elif isinstance(x, (np.ndarray, np.generic, jax.Array)):
        a = np.asarray(x)
        h.update(f"array:{a.dtype.str}:{a.shape}:".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):
        h.update(f"dc:{name}(".encode())
        skip = MESSAGE_ONLY_FIELDS.get(name, ())
        for f in dataclasses.fields(x):
            if f.name in skip:
                continue
            h.update(f"{f.name}=".encode())
            _feed(h, getattr(x, f.name))
        h.update(b")")
    elif isinstance(x, (tuple, list)):
        h.update(f"{name}[{len(x)}](".encode())
        for v in x:
            _feed(h, v)
        h.update(b")")
    elif isinstance(x, dict):
        h.update(f"{name}{{{len(x)}}}(".encode())
        for k in sorted(x, key=repr):
            _feed(h, k)
            _feed(h, x[k])
        h.update(b")")
    elif isinstance(x, (set, frozenset)):
        parts = sorted(static_digest(v) for v in x)
        h.update(f"{name}{{{len(parts)}}}({','.join(parts)})".encode())
    elif isinstance(x, np.dtype):
        h.update(f"dtype:{x.str};".encode())
    elif isinstance(x, type):
        h.update(f"type:{x.__module__}.{x.__qualname__};".encode())
    elif isinstance(x, functools.partial):
        h.update(b"partial(")
        _feed(h, x.func)
        _feed(h, x.args)
        _feed(h, dict(x.keywords))
        h.update(b")")
    elif callable(x) and hasattr(x, "__code__") and hasattr(x, "__qualname__"):
        # A function's code is the package's source (hashed apart); what it
        # closes over and its defaults are values, hashed here.
        h.update(f"fn:{x.__module__}.{x.__qualname__}(".encode())
        _feed(h, x.__defaults__)
        _feed(h, dict(x.__kwdefaults__ or {}))
        _feed(h, tuple(c.cell_contents for c in (x.__closure__ or ())))
        h.update(b")")
    else:
        raise Unkeyable(f"cannot key a static value of type {name}")


def static_digest(x) -> str:
    """A hex digest of a static configuration: equal digests for equal values,
    field by field (arrays by dtype, shape and bytes; floats by ``repr``, which
    round-trips). Raises :class:`Unkeyable` for a type it does not know."""
    h = hashlib.sha256()
    _feed(h, x)
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """A digest of every file of the ``formation`` package (names and bytes)."""
    return tree_digest(Path(__file__).resolve().parents[1])


def tree_digest(root: Path) -> str:
    """A digest of every file under ``root`` (``__pycache__`` left out): names and bytes."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts:
            h.update(str(path.relative_to(root)).encode() + b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def _cpu_identity() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor()
    keep = [line for line in text.splitlines() if line.split(":")[0].strip() in ("model name", "flags", "Features", "CPU part")]
    return "\n".join(sorted(set(keep)))


@functools.lru_cache(maxsize=1)
def _process_digest() -> str:
    """What every key of this process shares, but JAX's config (which may change)."""
    import jaxlib
    import ml_dtypes

    devices = jax.devices()
    backend = devices[0].client
    env = _environment()
    facts = (
        FORMAT,
        source_digest(),
        sys.version,
        np.__version__,
        ml_dtypes.__version__,
        jax.__version__,
        jaxlib.__version__,
        platform.machine(),
        platform.system(),
        _cpu_identity(),
        backend.platform,
        backend.platform_version,
        tuple(d.device_kind for d in devices),
        jax.process_count(),
        env,
    )
    return static_digest(facts)


def _option_names() -> list[str]:
    from jax._src import config as jax_config

    return sorted(jax_config.config._value_holders)


def _environment() -> dict:
    """The environment variables of the key: ``XLA_FLAGS``, ``LIBTPU_INIT_ARGS``
    and the ``JAX_*`` ones that are no config option's (those are read into
    their option, in the key by :func:`_config_values`)."""
    options = {name.upper() for name in _option_names()}
    return {
        k: v for k, v in sorted(os.environ.items())
        if k in ("XLA_FLAGS", "LIBTPU_INIT_ARGS") or (k.startswith("JAX_") and k not in options)
    }


def _config_values() -> dict:
    """Every JAX config option's value as this thread sees it, but
    :data:`CACHE_PLACEMENT_OPTIONS` and :data:`CLIENT_OPTIONS`."""
    from jax._src import config as jax_config

    holders = jax_config.config._value_holders
    return {name: repr(holders[name].value) for name in _option_names() if name not in CACHE_PLACEMENT_OPTIONS | CLIENT_OPTIONS}


def _arg_facts(args) -> tuple:
    leaves, tree = jax.tree.flatten(args)
    facts = []
    for x in leaves:
        aval = jax.typeof(x)
        sharding = repr(x.sharding) if isinstance(x, jax.Array) else None
        facts.append((tuple(aval.shape), str(aval.dtype), bool(getattr(aval, "weak_type", False)), sharding))
    return str(tree), tuple(facts)


def program_key(name: str, static, args, *, compiler_options=None, donate_argnums=()) -> str | None:
    """The store's key of program ``name`` (see the module docstring), or
    ``None`` where a static value cannot be keyed."""
    try:
        static_hex = static_digest(static)
    except Unkeyable as err:
        _warn_once("unkeyable", f"off for {name}: {err}")
        return None
    facts = (_process_digest(), _config_values(), name, dict(compiler_options or {}), tuple(donate_argnums), static_hex, _arg_facts(args))
    return static_digest(facts)

