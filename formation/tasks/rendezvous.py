"""Rendezvous: the group gathers within a radius with a small relative speed.

Metrics (per step): ``spread_m`` (largest distance of a participant from the
participants' centroid), ``rel_speed_m_s`` (largest speed relative to the
centroid velocity). Success: ``spread_m <= radius_m`` and ``rel_speed_m_s <=
max_rel_speed_m_s`` held for ``hold_s``. Failure: a participant grounds or is
lost (``agent_failure = "team"``, the default), or, with ``agent_failure =
"leave"``, fewer than two participants are left: a failed participant leaves
and the metrics are over the others. Reference for controllers: every participant is given the centroid at
the phase start (a pose tracker would converge on it; the consensus
controller ignores it and uses relative sensing).

Reward (team, per step): ``-(spread/radius) - 0.5 (rel_speed/max_rel_speed)``,
``+10`` on success, ``-10`` on failure.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from formation import dynamics
from formation.pytree import pytree_dataclass
from formation.errors import Where, check_table, number
from formation.tasks.base import Failure, TaskStep, Task, alive, budget_failure, hold_context, parse_agent_failure, team_reward

FIELDS = ("radius_m", "max_rel_speed_m_s", "hold_s", "agent_failure")
#: A rendezvous needs two participants: under ``agent_failure = "leave"`` it fails below that.
MIN_LEFT = 2


@dataclasses.dataclass(frozen=True)
class RendezvousCriteria:
    agents: tuple[int, ...]
    radius_m: float
    max_rel_speed_m_s: float
    hold_s: float
    agent_failure: str = "team"


@pytree_dataclass
class HoldState:
    held_s: jnp.ndarray
    hold_pose: jnp.ndarray


def parse(where: Where, raw: dict, ctx, agents):
    check_table(where, raw, FIELDS, required=("radius_m",))
    if len(agents) < 2:
        where.key("agents").fail([ctx.agent_names[i] for i in agents], "rendezvous needs at least 2 agents")
    return RendezvousCriteria(
        agents=agents,
        radius_m=number(where.key("radius_m"), raw["radius_m"], lo=0.0, lo_open=True),
        max_rel_speed_m_s=number(where.key("max_rel_speed_m_s"), raw.get("max_rel_speed_m_s", 0.02), lo=0.0, lo_open=True),
        hold_s=number(where.key("hold_s"), raw.get("hold_s", 0.0), lo=0.0),
        agent_failure=parse_agent_failure(where, raw),
    )


def _mask(c, a):
    return jnp.asarray([i in c.agents for i in range(a)], bool)


def group_metrics(state6, mask):
    """Spread (max distance to centroid) and max speed relative to the centroid."""
    w = mask.astype(state6.dtype)
    n = jnp.maximum(jnp.sum(w), 1.0)  # nobody left (agent_failure = "leave"): zeros, not NaN
    p = state6[:, :2]
    v = dynamics.inertial_velocity(state6)
    pc = jnp.sum(w[:, None] * p, axis=0) / n
    vc = jnp.sum(w[:, None] * v, axis=0) / n
    d = jnp.sqrt(jnp.sum((p - pc) ** 2, axis=-1))
    s = jnp.sqrt(jnp.sum((v - vc) ** 2, axis=-1))
    return jnp.max(jnp.where(mask, d, 0.0)), jnp.max(jnp.where(mask, s, 0.0)), pc


def init(c, wp, ws):
    s = ws.sliders.state
    mask = _mask(c, s.shape[0])
    _, _, pc = group_metrics(s, mask)
    pose = s[:, :3]
    pose = jnp.where(mask[:, None], jnp.concatenate([jnp.broadcast_to(pc, (s.shape[0], 2)), pose[:, 2:]], axis=-1), pose)
    return HoldState(held_s=jnp.zeros((), s.dtype), hold_pose=pose)


def step(c, ts, wp, ws, events, phase_time_s):
    s = ws.sliders.state
    a = s.shape[0]
    participants = _mask(c, a)
    leave = c.agent_failure == "leave"
    mask = participants & alive(ws) if leave else participants  # the ones who left are not judged
    spread, rel, _ = group_metrics(s, mask)
    ok = (spread <= c.radius_m) & (rel <= c.max_rel_speed_m_s)
    dt = wp.slider.timing.control_dt_s
    held = jnp.where(ok, ts.held_s + dt, 0.0)
    success = ok & (held >= c.hold_s - 1e-6)
    failure = budget_failure(ws, participants, leave=leave, min_left=MIN_LEFT)
    r = -(spread / c.radius_m) - 0.5 * (rel / c.max_rel_speed_m_s)
    r = r + jnp.where(success, 10.0, 0.0) - jnp.where(failure != Failure.NONE, 10.0, 0.0)
    return ts.replace(held_s=held), TaskStep(
        success=success, failure=failure, reward=team_reward(r, a), metrics={"spread_m": spread, "rel_speed_m_s": rel}
    )


def reference(c, ts, wp, ws, phase_time_s):
    return hold_context(ws, phase_time_s, ts.hold_pose)


TASK = Task(
    name="rendezvous",
    summary="gather within radius_m of the centroid, relative speeds below max_rel_speed_m_s, held for hold_s",
    fields=FIELDS,
    metric_names=("spread_m", "rel_speed_m_s"),
    parse=parse,
    init=init,
    step=step,
    reference=reference,
)
