"""Tasks that only fly: ``fly`` (keep flying for a time) and ``flight_time``
(fly until the air runs out, the paper's initial trial).

``fly``: success when the phase has lasted ``duration_s`` with no participant
grounded or lost (a slider leaving the table over a drop edge is lost) and, if
``allow_edge_contact = false``, none touching a bumper, and, if
``allow_collisions = false``, no collision between participants.
With ``agent_failure = "leave"`` a participant that grounds or is lost
leaves instead (the edge and collision rules and the metric are then over
the ones left): the phase fails only when none is left.
Metrics: ``min_edge_distance_m`` (closest approach of a disc rim to an edge).
Reward: ``+0.01`` per step flown, ``-10`` on failure.

``flight_time``: success when every participant has grounded with the phase
time within ``[min_flight_s, max_flight_s]``. Grounding earlier is failure
``GROUNDED``; still flying after ``max_flight_s`` is ``TIMEOUT``; being lost is
``LOST``. Metrics: ``pressure_bar`` (lowest participant tank pressure).
Reward: ``-1`` per step a participant is grounded early, ``+10`` on success.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from formation import air as air_model
from formation.pytree import pytree_dataclass
from formation.errors import Where, boolean, check_table, number
from formation.tasks.base import Failure, TaskStep, Task, alive, budget_failure, combine_failure, hold_context, parse_agent_failure, team_reward

FLY_FIELDS = ("duration_s", "allow_edge_contact", "allow_collisions", "agent_failure")
FLIGHT_TIME_FIELDS = ("min_flight_s", "max_flight_s")


@dataclasses.dataclass(frozen=True)
class FlyCriteria:
    agents: tuple[int, ...]
    duration_s: float
    allow_edge_contact: bool
    allow_collisions: bool
    agent_failure: str = "team"


@dataclasses.dataclass(frozen=True)
class FlightTimeCriteria:
    agents: tuple[int, ...]
    min_flight_s: float
    max_flight_s: float


@pytree_dataclass
class PoseState:
    hold_pose: jnp.ndarray


def _mask(agents, a):
    return jnp.asarray([i in agents for i in range(a)], bool)


def _init(c, wp, ws):
    return PoseState(hold_pose=ws.sliders.state[:, :3])


def _reference(c, ts, wp, ws, phase_time_s):
    return hold_context(ws, phase_time_s, ts.hold_pose)


def parse_fly(where: Where, raw: dict, ctx, agents):
    check_table(where, raw, FLY_FIELDS, required=("duration_s",))
    return FlyCriteria(
        agents=agents,
        duration_s=number(where.key("duration_s"), raw["duration_s"], lo=0.0, lo_open=True),
        allow_edge_contact=boolean(where.key("allow_edge_contact"), raw.get("allow_edge_contact", True)),
        allow_collisions=boolean(where.key("allow_collisions"), raw.get("allow_collisions", True)),
        agent_failure=parse_agent_failure(where, raw),
    )


def step_fly(c, ts, wp, ws, events, phase_time_s):
    s = ws.sliders.state
    a = s.shape[0]
    participants = _mask(c.agents, a)
    leave = c.agent_failure == "leave"
    mask = participants & alive(ws) if leave else participants  # the ones who left are not judged
    edge = jnp.where((not c.allow_edge_contact) & jnp.any(events.edge_hit & mask), int(Failure.EDGE_CONTACT), 0)
    pair = mask[:, None] & mask[None, :]
    coll = jnp.where((not c.allow_collisions) & jnp.any(events.collided_with & pair), int(Failure.COLLISION), 0)
    failure = combine_failure(budget_failure(ws, participants, leave=leave, min_left=1), edge, coll)
    success = phase_time_s >= c.duration_s - 1e-6
    r = wp.slider.platform.radius_m
    gap = jnp.minimum(s[:, :2] - r[:, None], wp.table.size_m - r[:, None] - s[:, :2])
    min_gap = jnp.min(jnp.where(mask[:, None], gap, jnp.inf))
    rew = 0.01 - jnp.where(failure != 0, 10.0, 0.0)
    return ts, TaskStep(success=success, failure=failure, reward=team_reward(rew, a), metrics={"min_edge_distance_m": min_gap})


def parse_flight_time(where: Where, raw: dict, ctx, agents):
    check_table(where, raw, FLIGHT_TIME_FIELDS, required=("min_flight_s", "max_flight_s"))
    lo = number(where.key("min_flight_s"), raw["min_flight_s"], lo=0.0)
    hi = number(where.key("max_flight_s"), raw["max_flight_s"], lo=lo)
    return FlightTimeCriteria(agents=agents, min_flight_s=lo, max_flight_s=hi)


def step_flight_time(c, ts, wp, ws, events, phase_time_s):
    a = ws.sliders.state.shape[0]
    mask = _mask(c.agents, a)
    grounded = ws.sliders.grounded
    all_down = jnp.all(grounded | ~mask)
    early = jnp.any(grounded & mask) & (phase_time_s < c.min_flight_s)
    lost = jnp.any(ws.lost & mask)
    late = ~all_down & (phase_time_s > c.max_flight_s)
    failure = combine_failure(
        jnp.where(lost, int(Failure.LOST), 0), jnp.where(early, int(Failure.GROUNDED), 0), jnp.where(late, int(Failure.TIMEOUT), 0)
    )
    success = all_down & ~early
    p = air_model.tank_pressure_bar(ws.sliders.air, wp.slider.air)
    rew = jnp.where(early, -1.0, 0.0) + jnp.where(success, 10.0, 0.0)
    return ts, TaskStep(
        success=success, failure=failure, reward=team_reward(rew, a), metrics={"pressure_bar": jnp.min(jnp.where(mask, p, jnp.inf))}
    )


FLY = Task(
    name="fly",
    summary="keep flying for duration_s: no grounding, no leaving the table (optionally no edge contact or collision)",
    fields=FLY_FIELDS,
    metric_names=("min_edge_distance_m",),
    parse=parse_fly,
    init=_init,
    step=step_fly,
    reference=_reference,
)

FLIGHT_TIME = Task(
    name="flight_time",
    summary="fly until the air runs out; succeed if grounding comes between min_flight_s and max_flight_s",
    fields=FLIGHT_TIME_FIELDS,
    metric_names=("pressure_bar",),
    parse=parse_flight_time,
    init=_init,
    step=step_flight_time,
    reference=_reference,
)

