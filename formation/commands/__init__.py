"""The ``formation`` subcommands (``formation.cli`` lists them).

Promises:

* ``formation.commands.NAME`` holds the command's parser only (``add_parser``)
  and imports nothing heavier than ``argparse``, so ``formation --help`` and
  a mistyped argument answer at once, without importing JAX.
* ``formation.commands.bodies.NAME`` holds what the command does, with the
  layers it needs imported at its top; :func:`deferred` imports it when the
  command runs. This is the CLI's one deferred import (``docs/architecture.md``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def deferred(name: str) -> Callable:
    """The ``func`` of command ``name``: imports its body when it runs.

    Args:
        name: the command (``formation.commands.bodies.<name>``).

    Returns:
        ``func(args) -> int``, which calls ``bodies.<name>.run(args)``.
    """

    def func(args) -> int:
        return importlib.import_module(f"formation.commands.bodies.{name}").run(args)

    func.__qualname__ = f"deferred({name!r})"
    return func
