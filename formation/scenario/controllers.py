"""Controllers named in a scenario file: the name checked against
:data:`formation.controllers.POLICIES`, the gains against its :class:`~formation.controllers.Gain`
records, and one kind of output per scenario (``docs/scenarios.md``).

Promises: :func:`parse_controller` returns a frozen :class:`ControllerSpec`
or raises :class:`~formation.errors.ScenarioError` naming the file, the
field and the value (an unknown policy lists the registered names).
"""

from __future__ import annotations

from typing import Any

from formation.controllers import POLICIES
from formation.errors import Where, array, check_table, integer, number, string
from formation.scenario.schema import ControllerSpec

def parse_controller(w: Where, raw) -> ControllerSpec:
    if isinstance(raw, str):
        raw = {"policy": raw}
    check_table(w, raw, ("policy", "gains"), required=("policy",))
    name = string(w.key("policy"), raw["policy"])
    if name not in POLICIES:
        w.key("policy").fail(name, f"unknown policy (registered: {', '.join(POLICIES)})")
    policy = POLICIES[name]
    wg = w.key("gains")
    given = check_table(wg, raw.get("gains", {}), tuple(policy.gains))
    gains: dict[str, Any] = {}
    for g, spec in policy.gains.items():
        gains[g] = _gain(wg.key(g), given[g], spec) if g in given else spec.default
    if policy.validate is not None:
        policy.validate(wg, gains)
    return ControllerSpec(policy=name, gains=tuple(sorted(gains.items())))


def _gain(w: Where, raw, spec):
    d = spec.default
    bounds = dict(lo=spec.lo, hi=spec.hi, lo_open=spec.lo_open)
    if isinstance(d, bool):
        w.fail(raw, "boolean gains are not supported")
    if isinstance(d, int):
        return integer(w, raw, lo=None if spec.lo is None else int(spec.lo), hi=None if spec.hi is None else int(spec.hi))
    if isinstance(d, float):
        return number(w, raw, **bounds)
    if isinstance(d, str):
        return string(w, raw, choices=spec.choices)
    if isinstance(d, tuple):
        array(w, raw, length=spec.length, min_length=1)
        if d and isinstance(d[0], str):
            return tuple(string(w.index(k), v, choices=spec.choices) for k, v in enumerate(raw))
        return tuple(number(w.index(k), v, **bounds) for k, v in enumerate(raw))
    raise TypeError(f"gain default of unsupported type {type(d).__name__}")


def check_outputs(w: Where, agents, phases) -> None:
    """All controllers of a scenario command the same kind of output."""
    kinds = {}
    for i, ph in enumerate(phases):
        for a, c in zip(agents, ph.controllers):
            if c.policy == "idle":
                continue
            kinds.setdefault(POLICIES[c.policy].output, (i, a.name, c.policy))
    if len(kinds) > 1:
        (k1, (i1, a1, p1)), (k2, (i2, a2, p2)) = list(kinds.items())[:2]
        w.key("phases").index(i2).key("controllers").fail(
            p2,
            f"policy of agent {a2!r} commands {k2}s but {p1!r} (agent {a1!r}, phase {i1}) commands {k1}s; "
            "a scenario uses one kind (idle counts as both)",
        )
