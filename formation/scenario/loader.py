"""Read a scenario file (TOML), validate every field, give a frozen Scenario.

Nothing runs before validation is complete: every unknown field, wrong type,
value out of range (a pose off the table, a negative pressure or one over the
tank rating, an unknown policy, task or agent) raises
:class:`~formation.errors.ScenarioError` naming the file, the dotted
field path and the value. The format is documented in ``docs/scenarios.md``.

This module reads files and the top-level fields; the sections are parsed by
:mod:`~formation.scenario.sections` (table, sensing, disturbance, agents),
:mod:`~formation.scenario.phases` (phases and their tasks) and
:mod:`~formation.scenario.controllers` (controller names and gains). Which
file a name means (:func:`resolve`, the bundled names) is
:mod:`formation.inputs`'s, which the command line checks before JAX is imported.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

from formation.errors import ScenarioError, Where, check_table, integer, number, string
from formation.inputs import SCENARIO_DIR, bundled_names, resolve
from formation.params import Timing
from formation.scenario.controllers import check_outputs
from formation.scenario.phases import parse_phases
from formation.scenario.schema import Scenario
from formation.scenario.sections import TANK_RATING_BAR, parse_agents, parse_air, parse_disturbance, parse_sensing, parse_table

FORMAT_VERSION = 1

_NAME = re.compile(r"^[a-z][a-z0-9_]*_v[0-9]+$")

TOP_FIELDS = ("format", "name", "description", "duration_s", "control_dt_s", "table", "sensing", "disturbance", "air", "agents", "phases")

__all__ = ["SCENARIO_DIR", "TANK_RATING_BAR", "bundled_names", "from_dict", "load", "loads", "resolve"]


def load(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario from a path or a bundled name."""
    path = resolve(name_or_path)
    shown = shown_path(path)
    return loads(read_text(path, shown), source=shown, default_name=path.stem)


def shown_path(path: Path) -> str:
    """How error messages name a scenario file (relative to the working directory if inside it)."""
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def read_text(path: Path, shown: str | None = None) -> str:
    """The text of a scenario file, which TOML requires to be UTF-8 (a UTF-8
    byte-order mark is dropped).

    Raises:
        ScenarioError: UTF-16 or other non-UTF-8 bytes, naming the file and the line.
    """
    shown = shown or str(path)
    data = path.read_bytes()
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ScenarioError(shown, "", None, "is UTF-16 text; a TOML file must be UTF-8 (save it as UTF-8)")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ScenarioError(shown, "", None, f"is not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); "
                            "a TOML file must be UTF-8") from None


def loads(text: str, *, source: str = "<string>", default_name: str | None = None) -> Scenario:
    """Validate a scenario given as TOML text.

    Args:
        text: the TOML document.
        source: shown in error messages (a file name).
        default_name: the scenario name if the file sets none.

    Raises:
        ScenarioError: on the first invalid field.
    """
    return from_dict(parse_toml(text, source), source=source, default_name=default_name)


def parse_toml(text: str, source: str = "<string>") -> dict:
    """The TOML tree of a scenario's text.

    Raises:
        ScenarioError: not TOML, or a number Python cannot read, naming the line.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", None, f"not valid TOML: {exc}") from None
    except ValueError as exc:  # tomllib converts numbers itself: e.g. past Python's digit limit
        raise ScenarioError(source, "", None, _unreadable_number(text, exc)) from None


_LONG_INTEGER = re.compile(r"^[ \t]*([A-Za-z0-9_.\-\"']+)[ \t]*=[ \t]*[+-]?(\d[\d_]*)", re.M)


def _unreadable_number(text: str, exc: ValueError) -> str:
    """Name the line and key of a number Python cannot convert (a 5000-digit integer)."""
    limit = sys.get_int_max_str_digits()
    for m in _LONG_INTEGER.finditer(text):
        digits = len(m.group(2).replace("_", ""))
        if limit and digits > limit:
            line = text[: m.start()].count("\n") + 1
            return f"line {line}: {m.group(1)} = <an integer of {digits} digits>: too long to read (at most {limit} digits)"
    return f"a value cannot be read: {exc}"


def from_dict(raw: dict, *, source: str = "<dict>", default_name: str | None = None) -> Scenario:
    """Validate an already parsed TOML tree (see :func:`loads`)."""
    w = Where(source)
    check_table(w, raw, TOP_FIELDS, required=("duration_s", "agents", "phases"))
    if "format" in raw:
        v = integer(w.key("format"), raw["format"])
        if v != FORMAT_VERSION:
            w.key("format").fail(v, f"unsupported format version (this reader knows {FORMAT_VERSION})")
    name = raw.get("name", default_name)
    if name is None:
        w.key("name").missing()
    name = string(w.key("name"), name)
    if not _NAME.match(name):
        w.key("name").fail(name, "must be a versioned lower-case name such as docking_v1")
    description = string(w.key("description"), raw.get("description", ""))
    duration = number(w.key("duration_s"), raw["duration_s"], lo=0.0, hi=3600.0, lo_open=True)
    dt = number(w.key("control_dt_s"), raw.get("control_dt_s", Timing().control_dt_s), lo=0.0, lo_open=True)
    try:
        Timing(control_dt_s=dt)
    except ValueError as exc:
        w.key("control_dt_s").fail(dt, str(exc))
    steps = duration / dt
    if abs(steps - round(steps)) > 1e-6:
        w.key("duration_s").fail(raw["duration_s"], f"must be a whole number of control steps ({dt:g} s)")

    table = parse_table(w.key("table"), raw.get("table", {}))
    agents = parse_agents(w.key("agents"), raw["agents"], table)
    sensing = parse_sensing(w.key("sensing"), raw.get("sensing", {}), len(agents))
    disturbance = parse_disturbance(w.key("disturbance"), raw.get("disturbance", {}))
    air = parse_air(w.key("air"), raw.get("air", {}))
    phases = parse_phases(w.key("phases"), raw["phases"], agents, table, duration)
    check_outputs(w, agents, phases)
    return Scenario(
        name=name,
        source=source,
        description=description,
        duration_s=duration,
        control_dt_s=dt,
        table=table,
        sensing=sensing,
        disturbance=disturbance,
        agents=agents,
        phases=phases,
        air=air,
    )
