"""``--vary NAME=DIST``: override a scenario field before validation and sampling.

Syntax (``docs/sweeps.md``)::

    NAME=DIST
    NAME := SEGMENT ( "." SEGMENT )*       a field as written in the TOML file
    SEGMENT := KEY [ "[" INDEX "]" ]        INDEX: an array element, from 0
    agents.SELECT.FIELD                     SELECT: an agent's name, its index, or *
    DIST := uniform(a, b) | normal(mu, sigma) | choice([v1, v2, ...]) | any TOML value (a number, an array, ...)

Examples: ``agents.chaser.mass_kg=normal(4.436,0.05)``,
``table.tilt_mrad=uniform(0,1)``, ``agents.*.pressure_bar=uniform(150,200)``,
``agents.0.position_m[0]=uniform(0.8,1.2)``, ``agents.target.stuck_closed=[3]``,
``sensing.position_std_m=0.01``.

Promises:

* An override replaces the field's value in the parsed TOML document, then the
  scenario loader validates the result as if the file said so: units, ranges
  (on the whole support of a distribution) and field names are the loader's.
* Every error names the ``--vary`` argument: a malformed argument, an unknown
  distribution, a section or agent that is not there, or the loader's own
  complaint about the overridden field.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import tomllib
from typing import Any

from formation.scenario.schema import N_THRUSTERS

#: Distribution calls an override may use (the scenario format's, ``formation.scenario.dist``).
DIST_KINDS = ("uniform", "normal", "choice")

_SEGMENT = re.compile(r"^(?P<key>[A-Za-z_][A-Za-z0-9_]*|\*|\d+)(?:\[(?P<index>\d+)\])?$")
_CALL = re.compile(r"^\s*(?P<kind>[A-Za-z_][A-Za-z0-9_]*)\s*\((?P<args>.*)\)\s*$")
#: Top-level arrays of tables whose elements are selected by ``name``, index or ``*``.
NAMED_ARRAYS = ("agents", "phases")
#: Per-thruster agent fields a file may write as one value (broadcast to the 8
#: thrusters) or leave out, with their defaults: ``FIELD[k]`` expands them.
PER_THRUSTER = {"thrust_scale": 1.0, "misalignment_deg": 0.0}


@dataclasses.dataclass(frozen=True)
class Override:
    """One parsed ``--vary`` argument.

    Attributes:
        text: the argument as given.
        name: the dotted NAME.
        path: ``((key, index_or_None), ...)`` segments.
        value: the TOML value to write (a number, a distribution string, ...).
    """

    text: str
    name: str
    path: tuple[tuple[str, int | None], ...]
    value: Any


def parse_override(text: str) -> Override:
    """Parse one ``NAME=DIST`` argument (syntax only).

    Raises:
        ValueError: naming the argument, on a malformed name or distribution.
    """
    if "=" not in text:
        raise ValueError(f"--vary {text!r}: expected NAME=DIST, e.g. agents.chaser.mass_kg=normal(4.436,0.05)")
    name, _, dist = text.partition("=")
    name, dist = name.strip(), dist.strip()
    if not name or not dist:
        raise ValueError(f"--vary {text!r}: expected NAME=DIST, e.g. agents.chaser.mass_kg=normal(4.436,0.05)")
    path = []
    for seg in name.split("."):
        m = _SEGMENT.match(seg)
        if not m:
            raise ValueError(f"--vary {text!r}: {seg!r} in {name!r} is not a field name, agent selector or key[index]")
        idx = m.group("index")
        path.append((m.group("key"), None if idx is None else int(idx)))
    return Override(text, name, tuple(path), _parse_value(text, dist))


def _parse_value(text: str, dist: str) -> Any:
    m = _CALL.match(dist)
    if m:
        kind = m.group("kind")
        if kind not in DIST_KINDS:
            raise ValueError(
                f"--vary {text!r}: unknown distribution {kind!r} (expected uniform(a,b), normal(mu,sigma) or a number)"
            )
        if kind == "choice":  # the loader checks the values and their range
            return f"choice({m.group('args').strip()})"
        args = [a.strip() for a in m.group("args").split(",")]
        if len(args) != 2:
            raise ValueError(f"--vary {text!r}: {kind} takes two numbers, got {len(args)}")
        for a in args:
            try:
                float(a)
            except ValueError:
                raise ValueError(f"--vary {text!r}: {a!r} is not a number") from None
        return f"{kind}({args[0]}, {args[1]})"
    try:
        return tomllib.loads(f"v = {dist}")["v"]
    except tomllib.TOMLDecodeError:
        raise ValueError(
            f"--vary {text!r}: {dist!r} is neither uniform(a,b), normal(mu,sigma) nor a TOML value (number, array, ...)"
        ) from None


def _select(doc: dict, o: Override, key: str, sel: str) -> list[tuple[int, dict]]:
    items = doc.get(key)
    if not isinstance(items, list) or not items:
        raise ValueError(f"--vary {o.text!r}: the scenario has no [[{key}]]")
    if sel == "*":
        return list(enumerate(items))
    if sel.isdigit():
        i = int(sel)
        if i >= len(items):
            raise ValueError(f"--vary {o.text!r}: {key} index {i} is out of range (the scenario has {len(items)})")
        return [(i, items[i])]
    found = [(i, a) for i, a in enumerate(items) if isinstance(a, dict) and a.get("name") == sel]
    if not found:
        names = [a.get("name", str(i)) for i, a in enumerate(items) if isinstance(a, dict)]
        raise ValueError(f"--vary {o.text!r}: no {key} named {sel!r} (the scenario has: {', '.join(map(str, names))})")
    return found


def apply_overrides(doc: dict, overrides: tuple[Override, ...]) -> tuple[dict, dict[str, Override]]:
    """Write the overrides into a copy of a parsed TOML document.

    Args:
        doc: the scenario file as parsed by :mod:`tomllib`.
        overrides: parsed ``--vary`` arguments, applied in order.

    Returns:
        ``(new_doc, touched)``: the new document, and the loader-style field
        paths written (``agents[0].mass_kg``) -> the override that wrote each.

    Raises:
        ValueError: naming the argument, when its path does not fit the document.
    """
    doc = copy.deepcopy(doc)
    touched: dict[str, Override] = {}
    for o in overrides:
        (head, head_idx), rest = o.path[0], o.path[1:]
        if head in NAMED_ARRAYS:
            if head_idx is not None or not rest or len(rest) < 2:
                raise ValueError(f"--vary {o.text!r}: write {head}.NAME_OR_INDEX_OR_*.FIELD")
            (sel, sel_idx), rest = rest[0], rest[1:]
            if sel_idx is not None:
                raise ValueError(f"--vary {o.text!r}: write {head}.{sel}.FIELD, not {sel}[{sel_idx}]")
            targets = [(f"{head}[{i}]", t) for i, t in _select(doc, o, head, sel)]
        else:
            targets = [("", doc)]
        for prefix, table in targets:
            path = list(rest) if head in NAMED_ARRAYS else list(o.path)
            where = prefix
            for j, (key, idx) in enumerate(path):
                if key == "*" or key.isdigit():
                    raise ValueError(f"--vary {o.text!r}: selector {key!r} is only allowed after {'/'.join(NAMED_ARRAYS)}")
                where = f"{where}.{key}" if where else key
                last = j == len(path) - 1
                if not isinstance(table, dict):
                    raise ValueError(f"--vary {o.text!r}: {where.rsplit('.', 1)[0]} is not a table")
                if last and idx is None:
                    table[key] = o.value
                    break
                if idx is not None:
                    if prefix.startswith("agents[") and j == 0 and key in PER_THRUSTER and not isinstance(table.get(key), list):
                        # One value stands for all 8 thrusters (each drawn on its
                        # own key either way, formation.scenario.sample).
                        table[key] = [table.get(key, PER_THRUSTER[key])] * N_THRUSTERS
                    arr = table.get(key)
                    if not isinstance(arr, list):
                        raise ValueError(
                            f"--vary {o.text!r}: {where} is not an array in the scenario file "
                            f"(set the whole field, e.g. {key}=[...])"
                        )
                    if idx >= len(arr):
                        raise ValueError(f"--vary {o.text!r}: {where}[{idx}] is out of range ({where} has {len(arr)})")
                    where = f"{where}[{idx}]"
                    if last:
                        arr[idx] = o.value
                        break
                    table = arr[idx]
                else:
                    if key == "controller" and isinstance(table.get(key), str):
                        table[key] = {"policy": table[key]}  # the file's short form
                    table = table.setdefault(key, {})
            touched[where] = o
    return doc, touched


def blame(field: str, touched: dict[str, Override]) -> Override | None:
    """The override that wrote ``field`` (a loader error's path), if any."""
    for path, o in touched.items():
        if field == path or field.startswith(path + ".") or field.startswith(path + "[") or path.startswith(field + "."):
            return o
    return None
