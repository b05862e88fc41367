"""The ``formation`` subcommands (``formation.cli`` lists them).

Promises:

* ``formation.commands.NAME`` holds the command's parser only (``add_parser``)
  and imports nothing heavier than ``argparse`` and :mod:`formation.inputs`
  (standard library only), so ``formation --help`` and a mistyped argument
  answer at once, without importing JAX.
* A command may also give ``deferred`` a ``check(args)``: the checks that need
  only the command line and the files (does the scenario exist, is a ``--fit``
  name known, does anything answer at ``--address``), run before the body is
  imported, so input that would stop the command stops it at once. Each rule
  is written once, in :mod:`formation.inputs` or the check itself; the body
  does not check it again.
* A command whose recording needs rerun picks that body only when it records
  (``bodies.run_record``, ``bodies.sweep_record``), so the others do not
  import rerun.
* ``formation.commands.bodies.NAME`` holds what the command does, with the
  layers it needs imported at its top; :func:`deferred` imports it when the
  command runs. This is the CLI's one deferred import (``docs/architecture.md``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def deferred(name: str, check: Callable | None = None, body: Callable | None = None) -> Callable:
    """The ``func`` of command ``name``: imports its body when it runs.

    Args:
        name: the command (``formation.commands.bodies.<name>``).
        check: ``check(args)``, run first; it raises a user error
            (``ValueError``, ``OSError``) for input the body would stop at.
        body: ``body(args) -> module name`` under ``formation.commands.bodies``,
            where the body depends on the arguments (``run_record`` imports
            rerun, ``run`` does not); default ``name``.

    Returns:
        ``func(args) -> int``, which calls ``check(args)``, then the body's
        ``run(args)``.
    """

    def func(args) -> int:
        if check is not None:
            check(args)
        module = name if body is None else body(args)
        return importlib.import_module(f"formation.commands.bodies.{module}").run(args)

    func.__qualname__ = f"deferred({name!r})"
    return func
