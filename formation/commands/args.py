"""Argument types shared by the subcommands: checked when the line is parsed.

Promises:

* Every type here rejects a bad value with ``argparse.ArgumentTypeError``, so
  argparse prints ``formation CMD: error: argument --NAME: ...`` (one line,
  exit 2) before anything is flown.
* One rule for files the CLI writes (``--out``, ``--rerun``, ``--figures``):
  the parent directory must exist (it is never created silently), and a file
  argument must not be an existing directory.
"""

from __future__ import annotations

import argparse
from pathlib import Path

#: Seeds of ``jax.random.PRNGKey`` the CLI accepts: unsigned 32-bit
#: (``formation.sweep.spec.SweepSpec`` checks the same range).
SEED_LIMIT = 2**32


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def positive_int(text: str) -> int:
    """An integer >= 1 (run counts, chunk sizes, CPU counts)."""
    v = _int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {v}")
    return v


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (run indices)."""
    v = _int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def seed(text: str) -> int:
    """A seed in ``[0, 2**32)``."""
    v = _int(text)
    if not 0 <= v < SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 2**32), got {v}")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0 (timeouts, lengths)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0 < v < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return v


def check_parent(path: Path) -> Path:
    """``path`` if its parent directory exists, else ``ArgumentTypeError``."""
    parent = path.parent
    if not parent.is_dir():
        what = "is not a directory" if parent.exists() else "does not exist"
        raise argparse.ArgumentTypeError(f"{path}: the directory {parent} {what} (create it first)")
    return path


def output_file(text: str) -> Path:
    """A file to write: not a directory, in an existing directory."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a directory; give a file name, e.g. {path / 'results.parquet'}")
    return check_parent(path)


def output_dir(text: str) -> Path:
    """A directory to write into (made if missing; its parent must exist)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} exists and is not a directory")
    return check_parent(path)
