"""The ``formation`` command line.

Promises:

* Each subcommand lives in its own module under ``formation.commands`` and
  exposes ``add_parser(subparsers)`` (which sets ``func`` on its parser), so
  this module stays a thin, explicit registry.
* One error path: a user error (a bad argument, a bad or missing file, a
  malformed scenario, a results file that is not a sweep's) prints one line
  ``formation COMMAND: error: ...`` naming the argument or the file, and
  exits with status 2, never a traceback. Argument parsing errors take the
  same form (no usage block).
* Exit codes (``docs/cli.md``): 0 done (for ``run``: the mission succeeded),
  1 the mission failed (``formation run``), 2 user error, 3 internal error
  (a bug: the traceback is printed), 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
import warnings

from formation import __version__
from formation.cache import enable_compilation_cache

#: Subcommand modules, in the order ``formation --help`` lists them.
COMMANDS: tuple[str, ...] = ("run", "sweep", "report", "view", "trial", "openloop", "fit")

#: Exit statuses (``docs/cli.md``).
EXIT_OK, EXIT_MISSION_FAILED, EXIT_USER_ERROR, EXIT_INTERNAL_ERROR, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

#: Exceptions that mean "the user gave something wrong". Every check in the
#: package raises one of these with a message naming the argument, file,
#: field or value (``ScenarioError`` is a ``ValueError``; ``OSError`` covers a
#: missing, unreadable or misplaced file).
USER_ERRORS = (ValueError, OSError)

DESCRIPTION = "Simulate Slider air-bearing platforms flying in formation: single runs, Monte Carlo sweeps, recordings."
EPILOG = "exit status: 0 done, 1 mission failed (formation run), 2 user error, 3 internal error, 130 interrupted"


class Parser(argparse.ArgumentParser):
    """``argparse`` with the CLI's one-line errors (``prog: error: ...``, exit 2)."""

    def error(self, message: str):  # noqa: D102  (argparse's hook)
        self.exit(EXIT_USER_ERROR, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="formation", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("--version", action="version", version=f"formation {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        importlib.import_module(f"formation.commands.{name}").add_parser(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    """The message of a user error on one line (an ``OSError`` names its file)."""
    if isinstance(exc, OSError) and exc.filename is not None and str(exc.filename) not in str(exc.args[-1]):
        text = f"{exc.filename}: {exc.strerror or exc}"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def _one_line_warning(command: str):
    """``warnings.showwarning`` that prints ``formation CMD: warning: ...`` on one line."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"formation {command}: warning: {' '.join(str(message).split())}", file=file or sys.stderr)

    return show


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USER_ERROR
    # A second run of the same scenario loads its compiled step from disk
    # (formation.cache; after parsing, so that --help never imports JAX).
    enable_compilation_cache()
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _one_line_warning(args.command)
            return int(args.func(args) or EXIT_OK)
    except KeyboardInterrupt:
        print(f"formation {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except USER_ERRORS as exc:
        print(f"formation {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USER_ERROR
    except Exception:  # a bug: keep the traceback, and a status apart from "mission failed"
        traceback.print_exc()
        print(f"formation {args.command}: internal error (a bug; please report the traceback above)", file=sys.stderr)
        return EXIT_INTERNAL_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
