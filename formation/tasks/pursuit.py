"""Pursuit-evasion: a competitive task, each side with its own air and its own
reward (``docs/scenarios.md``, ``docs/env.md``).

Fields: ``pursuer``, ``evader`` (agent names, both of the phase's agents),
``capture_m`` (centre distance that counts as capture, default 0.4 m: the
discs' 0.3 m plus a 0.1 m reach), ``flee_m`` (how far ahead of the pursuer
the evader's reference lies, default 1.0 m), ``margin_m`` (the evader's
reference keeps this far from the edges, default 0.4 m).

Success is the pursuer's win: the centres within ``capture_m``. The evader
wins by lasting the phase's ``timeout_s`` (the phase then fails with
``TIMEOUT``). Each side keeps its own tank (the scenario's ``pressure_bar``
per agent): a side that grounds or is lost fails the phase (the usual
``GROUNDED`` / ``LOST``) and loses.

Reward, per agent (zero-sum, not a team reward): the pursuer earns
``-d / flee_m`` per step and the evader ``+d / flee_m`` (``d``: the centre
distance); on capture the pursuer gets ``+10`` and the evader ``-10``; a side
that grounds or is lost gets ``-10`` and the other ``+10``. Train with the
env's team terms off (``success_bonus = failure_penalty = 0``,
``docs/env.md``): they pay both sides alike.

Metrics: ``distance_m``. Reference for controllers: the pursuer is shown the
evader's pose and velocity (pure pursuit); the evader is shown the point
``flee_m`` from the pursuer through itself, clamped ``margin_m`` inside the
table (a pose tracker flees along the line of sight and slides along the
edges); non-participants hold their pose.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from formation import dynamics
from formation.errors import Where, check_table, number
from formation.pytree import pytree_dataclass
from formation.tasks.base import Failure, Task, TaskStep, budget_failure, hold_context
from formation.tasks.common import agent_index

FIELDS = ("pursuer", "evader", "capture_m", "flee_m", "margin_m")
#: Capture / loss payoff (the scale of every task's success and failure reward).
WIN = 10.0


@dataclasses.dataclass(frozen=True)
class PursuitCriteria:
    agents: tuple[int, ...]
    pursuer: int
    evader: int
    capture_m: float
    flee_m: float
    margin_m: float
    table_size_m: tuple[float, float]


@pytree_dataclass
class PursuitState:
    hold_pose: jnp.ndarray


def parse(where: Where, raw: dict, ctx, agents):
    check_table(where, raw, FIELDS, required=("pursuer", "evader"))
    pursuer = agent_index(where.key("pursuer"), raw["pursuer"], ctx)
    evader = agent_index(where.key("evader"), raw["evader"], ctx)
    if pursuer == evader:
        where.key("evader").fail(raw["evader"], "must differ from the pursuer")
    for role, idx in (("pursuer", pursuer), ("evader", evader)):
        if idx not in agents:
            where.key(role).fail(raw[role], "must be one of the phase's agents")
    return PursuitCriteria(
        agents=agents,
        pursuer=pursuer,
        evader=evader,
        capture_m=number(where.key("capture_m"), raw.get("capture_m", 0.4), lo=2 * ctx.radius_m, lo_open=True),
        flee_m=number(where.key("flee_m"), raw.get("flee_m", 1.0), lo=0.0, lo_open=True),
        margin_m=number(where.key("margin_m"), raw.get("margin_m", 0.4), lo=ctx.radius_m),
        table_size_m=tuple(ctx.table_size_m),
    )


def init(c, wp, ws):
    return PursuitState(hold_pose=ws.sliders.state[:, :3])


def _distance(c, s):
    return jnp.linalg.norm(s[c.pursuer, :2] - s[c.evader, :2])


def step(c, ts, wp, ws, events, phase_time_s):
    s = ws.sliders.state
    a = s.shape[0]
    d = _distance(c, s)
    captured = d <= c.capture_m
    one = jnp.zeros((a,), bool)
    p_out = budget_failure(ws, one.at[c.pursuer].set(True)) != int(Failure.NONE)
    e_out = budget_failure(ws, one.at[c.evader].set(True)) != int(Failure.NONE)
    failure = jnp.where(p_out | e_out, budget_failure(ws, one.at[c.pursuer].set(True).at[c.evader].set(True)), 0).astype(jnp.int32)
    success = captured & (failure == 0)
    # The pursuer's payoff; the evader's is its negative (zero-sum).
    pay = -d / c.flee_m + WIN * success.astype(s.dtype) + WIN * (e_out & ~p_out).astype(s.dtype) - WIN * (p_out & ~e_out).astype(s.dtype)
    reward = jnp.zeros((a,), s.dtype).at[c.pursuer].set(pay).at[c.evader].set(-pay)
    return ts, TaskStep(success=success, failure=failure, reward=reward, metrics={"distance_m": d})


def reference(c, ts, wp, ws, phase_time_s):
    s = ws.sliders.state
    ctx = hold_context(ws, phase_time_s, ts.hold_pose)
    p, e = s[c.pursuer, :2], s[c.evader, :2]
    away = e - p
    away = away / jnp.maximum(jnp.linalg.norm(away), 1e-6)
    lo = jnp.asarray([c.margin_m, c.margin_m], s.dtype)
    hi = jnp.asarray(c.table_size_m, s.dtype) - c.margin_m
    flee = jnp.clip(e + c.flee_m * away, lo, hi)
    v = dynamics.inertial_velocity(s)
    ref_pose = ctx.ref_pose.at[c.pursuer, :2].set(e).at[c.evader, :2].set(flee)
    ref_vel = ctx.ref_velocity.at[c.pursuer, :2].set(v[c.evader])
    return ctx.replace(ref_pose=ref_pose, ref_velocity=ref_vel)


TASK = Task(
    name="pursuit",
    summary="the pursuer closes within capture_m of the evader (its win) before timeout_s (the evader's); zero-sum per-agent reward",
    fields=FIELDS,
    metric_names=("distance_m",),
    parse=parse,
    init=init,
    step=step,
    reference=reference,
)
