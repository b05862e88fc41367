"""Bernoulli thruster faults of a scenario file (``[[agents.faults]]``,
``docs/scenarios.md``, "Faults"): parsing and their thruster masks.

Promises: :func:`parse_faults` validates an agent's fault tables completely
(a bad field raises :class:`~formation.errors.ScenarioError` naming the file,
the field and the value) and gives :class:`~formation.scenario.schema.FaultSpec`
records whose random parts are distributions, drawn per run by
:mod:`formation.scenario.sample` like every dispersed field (so they are
seeded, reproducible and recorded by field path). :func:`thruster_masks`
turns an agent's static ``stuck_*`` lists and the drawn faults into the
``(N,)`` ``stuck_closed``, ``stuck_open`` and ``fault_start_s`` leaves of
:class:`formation.params.ThrusterParams`; it is jittable.

Where several faults hit one thruster in a run, stuck open wins over stuck
closed (as for the static lists) and the earliest onset applies.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from formation.errors import Where, array, check_table, number, string
from formation.scenario.dist import Bernoulli, Choice, Fixed, parse_dist
from formation.scenario.schema import N_THRUSTERS, FaultSpec

FAULT_FIELDS = ("probability", "thruster", "stuck", "start_s")
#: ``stuck`` values and the probability of "open" each gives.
STUCK_MODES = {"open": 1.0, "closed": 0.0, "random": 0.5}
#: Onset of every fault, s: the bound on ``start_s`` (an hour, the longest run).
MAX_START_S = 3600.0


def _thruster(w: Where, raw) -> Fixed | Choice:
    d = parse_dist(w, raw, lo=1, hi=N_THRUSTERS)
    values = (d.value,) if isinstance(d, Fixed) else getattr(d, "values", None)
    if values is None or any(not float(v).is_integer() for v in values):
        w.fail(raw, f"must be a thruster number 1..{N_THRUSTERS} or choice([...]) of thruster numbers")
    if isinstance(d, Choice) and len(set(values)) != len(values):
        w.fail(raw, "lists a thruster twice")
    return d


def parse_faults(w: Where, raw: Any) -> tuple[FaultSpec, ...]:
    """An agent's ``faults`` array of tables."""
    array(w, raw)
    out = []
    for j, f in enumerate(raw):
        wf = w.index(j)
        check_table(wf, f, FAULT_FIELDS, required=("stuck",))
        p = number(wf.key("probability"), f.get("probability", 1.0), lo=0.0, hi=1.0)
        stuck = string(wf.key("stuck"), f["stuck"], choices=tuple(STUCK_MODES))
        mode = STUCK_MODES[stuck]
        out.append(
            FaultSpec(
                happens=Bernoulli(p) if 0.0 < p < 1.0 else Fixed(p),
                thruster=_thruster(wf.key("thruster"), f["thruster"]) if "thruster" in f else Choice(tuple(float(k) for k in range(1, N_THRUSTERS + 1))),
                stuck_open=Bernoulli(mode) if stuck == "random" else Fixed(mode),
                start_s=parse_dist(wf.key("start_s"), f.get("start_s", 0.0), lo=0.0, hi=MAX_START_S),
            )
        )
    return tuple(out)


def fault_fields(prefix: str, faults: tuple[FaultSpec, ...]):
    """``(path, dist)`` of every random part of the faults, in file order."""
    out = []
    for j, f in enumerate(faults):
        p = f"{prefix}.faults[{j}]"
        out += [(f"{p}.happens", f.happens), (f"{p}.thruster", f.thruster), (f"{p}.stuck_open", f.stuck_open), (f"{p}.start_s", f.start_s)]
    return out


def thruster_masks(stuck_closed: tuple[int, ...], stuck_open: tuple[int, ...], prefix: str, faults, values: dict, dtype):
    """``(N,)`` ``stuck_closed``, ``stuck_open`` (bool) and ``fault_start_s`` of one agent.

    Args:
        stuck_closed, stuck_open: the agent's static lists (faults from t = 0).
        prefix: the agent's field path, e.g. ``agents[0]``.
        faults: its :class:`FaultSpec` records.
        values: the run's drawn values by field path.
        dtype: float dtype of ``fault_start_s``.
    """
    closed = np.zeros(N_THRUSTERS, bool)
    opened = np.zeros(N_THRUSTERS, bool)
    closed[[n - 1 for n in stuck_closed]] = True
    opened[[n - 1 for n in stuck_open]] = True
    closed_j, opened_j = jnp.asarray(closed), jnp.asarray(opened)
    # The static faults start at 0; a thruster without any fault keeps inf
    # until the end (then 0: its onset is never used).
    start = jnp.where(closed_j | opened_j, 0.0, jnp.inf).astype(dtype)
    numbers = jnp.arange(1, N_THRUSTERS + 1, dtype=dtype)
    for j in range(len(faults)):
        p = f"{prefix}.faults[{j}]"
        hit = (values[f"{p}.happens"] > 0.5) & (jnp.round(values[f"{p}.thruster"]) == numbers)
        is_open = values[f"{p}.stuck_open"] > 0.5
        opened_j = opened_j | (hit & is_open)
        closed_j = closed_j | (hit & ~is_open)
        start = jnp.where(hit, jnp.minimum(start, values[f"{p}.start_s"]), start)
    start = jnp.where(jnp.isinf(start), 0.0, start).astype(dtype)
    return closed_j, opened_j, start
