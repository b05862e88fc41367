"""Validation errors that name the file, the dotted field path and the value.

Every check of a scenario file (:mod:`formation.scenario`, and the task and
controller tables that :mod:`formation.tasks` and :mod:`formation.controllers`
parse themselves) raises :class:`ScenarioError` with a message of the form::

    scenarios/x.toml: agents[1].pressure_bar = -3.0: must be >= 0

:class:`Where` carries the file and the path while the loader walks the TOML
tree, so each check only states what is wrong. This module is part of the core
layer (it imports nothing of the project), so every layer that reads part of a
file can use it (``docs/architecture.md``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Iterable, NoReturn


#: Largest and smallest normal float32 (``numpy.finfo(numpy.float32)``): a
#: scenario number outside them would become inf or 0 in a float32 run.
FLOAT32_MAX = 3.4028234663852886e38
FLOAT32_TINY = 1.1754943508222875e-38


class ScenarioError(ValueError):
    """A scenario file (or string) is malformed or out of range.

    Attributes:
        source: the file (or ``"<string>"``).
        field: the dotted field path, e.g. ``agents[1].pressure_bar`` (may be empty).
        value: the offending value (``None`` for a missing field).
    """

    def __init__(self, source: str, field: str, value: Any, message: str):
        self.source, self.field, self.value = source, field, value
        head = source
        if field:
            head += f": {field}" + ("" if value is _MISSING else f" = {_fmt(value)}")
        super().__init__(f"{head}: {message}")


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


_MISSING: Any = _Missing()


def _fmt(value: Any) -> str:
    """A value as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_fmt(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return repr(value)


@dataclasses.dataclass(frozen=True)
class Where:
    """A position in the TOML tree: the source file and a dotted path."""

    source: str
    path: str = ""

    def key(self, name: str) -> "Where":
        return Where(self.source, f"{self.path}.{name}" if self.path else name)

    def index(self, i: int) -> "Where":
        return Where(self.source, f"{self.path}[{i}]")

    def fail(self, value: Any, message: str) -> NoReturn:
        raise ScenarioError(self.source, self.path, value, message)

    def missing(self) -> NoReturn:
        raise ScenarioError(self.source, self.path, _MISSING, "required field is missing")


# --- small typed readers -----------------------------------------------------


def check_table(where: Where, raw: Any, allowed: Iterable[str], required: Iterable[str] = ()) -> dict:
    """``raw`` must be a table whose keys are in ``allowed`` and include ``required``."""
    if not isinstance(raw, dict):
        where.fail(raw, f"must be a table, got {type(raw).__name__}")
    allowed = tuple(allowed)
    for k in raw:
        if k not in allowed:
            where.key(k).fail(raw[k], f"unknown field (expected one of: {', '.join(allowed)})")
    for k in required:
        if k not in raw:
            where.key(k).missing()
    return raw


def number(where: Where, value: Any, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False) -> float:
    """A finite real (TOML int or float, not bool) within optional bounds."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        where.fail(value, f"must be a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        where.fail(value, "must be finite")
    check_range(where, value, v, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
    return v


def check_range(where: Where, shown: Any, v: float, *, lo=None, hi=None, lo_open=False, hi_open=False,
                what: str = "") -> None:
    """Raise unless ``lo <= v <= hi`` (strict where ``*_open``) and float32, the
    simulation's default precision, holds ``v`` (no overflow to inf, no
    underflow to 0)."""
    if abs(v) > FLOAT32_MAX:
        where.fail(shown, f"{what}is too large for float32, the simulation's precision (|x| <= {FLOAT32_MAX:.3g})")
    if v != 0 and abs(v) < FLOAT32_TINY:
        where.fail(shown, f"{what}is too small for float32, the simulation's precision (|x| >= {FLOAT32_TINY:.3g} or 0)")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        where.fail(shown, f"{what}must be {'>' if lo_open else '>='} {_num(lo)}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        where.fail(shown, f"{what}must be {'<' if hi_open else '<='} {_num(hi)}")


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def integer(where: Where, value: Any, *, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        where.fail(value, f"must be an integer, got {type(value).__name__}")
    check_range(where, value, value, lo=lo, hi=hi)
    return int(value)


def string(where: Where, value: Any, *, choices: Iterable[str] | None = None) -> str:
    if not isinstance(value, str):
        where.fail(value, f"must be a string, got {type(value).__name__}")
    if choices is not None:
        choices = tuple(choices)
        if value not in choices:
            where.fail(value, f"must be one of: {', '.join(choices)}")
    return value


def boolean(where: Where, value: Any) -> bool:
    if not isinstance(value, bool):
        where.fail(value, f"must be true or false, got {type(value).__name__}")
    return value


def array(where: Where, value: Any, *, length: int | None = None, min_length: int = 0) -> list:
    if not isinstance(value, list):
        where.fail(value, f"must be an array, got {type(value).__name__}")
    if length is not None and len(value) != length:
        where.fail(value, f"must have {length} elements, got {len(value)}")
    if len(value) < min_length:
        where.fail(value, f"must have at least {min_length} elements, got {len(value)}")
    return value
