"""What every task provides, and what a task tells the controllers.

A *task* is one phase's objective. It is a :class:`Task` record of pure
functions registered by name in :data:`formation.tasks.TASKS`:

* ``parse(where, raw, ctx, agents) -> criteria``: validate the phase's task
  fields ``raw`` for the participant indices ``agents`` (raising
  :class:`~formation.scenario.ScenarioError`), giving a frozen, hashable
  *criteria* object (static configuration);
* ``init(criteria, world_params, world_state) -> task_state``: at the step the
  phase starts (captures e.g. hold poses; a pytree of arrays);
* ``step(criteria, task_state, world_params, world_state, events, phase_time_s)
  -> (task_state, TaskStep)``: after every control step of the phase: metrics,
  success, failure reason, reward;
* ``reference(criteria, task_state, world_params, world_state, phase_time_s)
  -> PolicyContext``: what the controllers are told (one per agent).

All of it is written for one environment (``A`` agents) and is jittable and
``vmap``-able over environments; only static criteria are branched on.

Every task fails a phase whose participant grounds (its tank fell below the
bearing set point) or is lost off a drop edge: the air budget is part of every
outcome (:func:`budget_failure`). The ``rendezvous``, ``formation``, ``fly``
and ``docking`` tasks take ``agent_failure = "leave"`` instead
(:func:`parse_agent_failure`): the failed participant leaves and the phase
goes on with the others, by each task's rule (``docs/scenarios.md``).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, Callable

import jax.numpy as jnp

from formation.errors import string
from formation.pytree import pytree_dataclass


class Failure(enum.IntEnum):
    """Why a phase failed (``0``: it did not)."""

    NONE = 0
    TIMEOUT = 1  #: the phase's timeout passed without success
    GROUNDED = 2  #: a participant ran out of air (or grounded too early)
    LOST = 3  #: a participant fell off a drop edge
    HARD_DOCK = 4  #: contact between chaser and target outside the docking tolerances
    OUT_OF_TIME = 5  #: the scenario's duration ended during the phase
    EDGE_CONTACT = 6  #: a participant touched a bumper where the task forbids it
    COLLISION = 7  #: participants collided where the task forbids it


#: Phase status codes in rollout outputs.
NOT_REACHED, ACTIVE, SUCCEEDED, FAILED = 0, 1, 2, 3


@pytree_dataclass
class PolicyContext:
    """The current phase's reference for one agent (leaves batch over agents).

    Attributes:
        index: int32, the agent's own index.
        active: bool, the controller should act (True for every agent while
            the run goes on; non-participants are asked to hold their pose).
        ref_pose: ``(3,)`` inertial reference ``[x (m), y (m), theta (rad)]``.
        ref_velocity: ``(3,)`` its rate ``[v_x, v_y (m/s, inertial), r (rad/s)]``.
        ref_accel: ``(3,)`` its second derivative.
        formation_offset_m: ``(A, 2)`` desired inertial position of every agent
            relative to the formation reference point, now (formation keeping).
        formation_rate_m_s: ``(A, 2)`` time derivative of ``formation_offset_m``.
        leader: int32 leader agent (-1: none).
        partner: int32 docking partner (-1: none).
        port_angle_rad: own docking port, angle on the rim from X_B.
        partner_port_angle_rad: the partner's docking port angle.
        phase_time_s: time since the phase started, s.
        step: int32, control steps since the run started.
    """

    index: jnp.ndarray
    active: jnp.ndarray
    ref_pose: jnp.ndarray
    ref_velocity: jnp.ndarray
    ref_accel: jnp.ndarray
    formation_offset_m: jnp.ndarray
    formation_rate_m_s: jnp.ndarray
    leader: jnp.ndarray
    partner: jnp.ndarray
    port_angle_rad: jnp.ndarray
    partner_port_angle_rad: jnp.ndarray
    phase_time_s: jnp.ndarray
    step: jnp.ndarray


def hold_context(world_state, phase_time_s, hold_pose) -> PolicyContext:
    """A context that asks every agent to hold ``hold_pose`` ``(A, 3)``."""
    s = world_state.sliders.state
    a = s.shape[0]
    dtype = s.dtype
    z3 = jnp.zeros((a, 3), dtype)
    return PolicyContext(
        index=jnp.arange(a, dtype=jnp.int32),
        active=jnp.ones((a,), bool),
        ref_pose=hold_pose,
        ref_velocity=z3,
        ref_accel=z3,
        formation_offset_m=jnp.zeros((a, a, 2), dtype),
        formation_rate_m_s=jnp.zeros((a, a, 2), dtype),
        leader=jnp.full((a,), -1, jnp.int32),
        partner=jnp.full((a,), -1, jnp.int32),
        port_angle_rad=jnp.zeros((a,), dtype),
        partner_port_angle_rad=jnp.zeros((a,), dtype),
        phase_time_s=jnp.full((a,), phase_time_s, dtype),
        step=jnp.broadcast_to(world_state.step, (a,)).astype(jnp.int32),
    )


@pytree_dataclass
class TaskStep:
    """One control step's verdict of a task.

    Attributes:
        success: bool, the success criteria hold (held long enough, where a
            hold time applies) at this step.
        failure: int32 :class:`Failure` code (0: none); wins over ``success``.
        reward: ``(A,)`` shaped reward of the step (team reward, broadcast;
            see ``docs/scenarios.md``).
        metrics: dict of named scalar metrics (the task's ``metric_names``).
    """

    success: jnp.ndarray
    failure: jnp.ndarray
    reward: jnp.ndarray
    metrics: dict


@dataclasses.dataclass(frozen=True)
class ParseContext:
    """What a task's parser knows of the scenario."""

    agent_names: tuple[str, ...]
    table_size_m: tuple[float, float]
    radius_m: float


@dataclasses.dataclass(frozen=True)
class Task:
    """A registered task (see the module docstring for the contract).

    Attributes:
        name: registry name.
        summary: one line for ``docs`` and errors.
        fields: the task-specific field names a phase may set.
        metric_names: names of ``TaskStep.metrics``.
        parse, init, step, reference: the functions.
        capture: optional ``criteria -> (i, j, latch)``: the pair whose touch at
            the task's success is the task's own (docking's capture: not a
            contact event, nor a collision), and whether it latches them
            (:mod:`formation.tasks.contact`); None: no such pair.
    """

    name: str
    summary: str
    fields: tuple[str, ...]
    metric_names: tuple[str, ...]
    parse: Callable[..., Any]
    init: Callable[..., Any]
    step: Callable[..., Any]
    reference: Callable[..., Any]
    capture: Callable[..., Any] | None = None


def participants_mask(agents: tuple[int, ...], n_agents: int) -> jnp.ndarray:
    """``(A,)`` bool mask of the participant indices (static)."""
    m = [False] * n_agents
    for i in agents:
        m[i] = True
    return jnp.asarray(m, bool)


#: What a participant's own failure (grounded, lost) does to a phase
#: (``docs/env.md``, "Agent removal"): ``team`` fails the phase; ``leave``
#: removes the agent and the others go on.
AGENT_FAILURE_MODES = ("team", "leave")


def parse_agent_failure(where, raw: dict) -> str:
    """The phase's ``agent_failure`` field (one of :data:`AGENT_FAILURE_MODES`,
    default ``"team"``: every file without it keeps its meaning)."""
    return string(where.key("agent_failure"), raw.get("agent_failure", "team"), choices=AGENT_FAILURE_MODES)


def alive(world_state) -> jnp.ndarray:
    """``(A,)`` bool: the agent is neither grounded nor lost."""
    return ~(world_state.sliders.grounded | world_state.lost)


def budget_failure(world_state, participants, *, leave: bool = False, min_left: int = 1) -> jnp.ndarray:
    """Failure code from the air budget and the table: GROUNDED if a participant
    grounded, else LOST if one fell off, else NONE (int32 scalar).

    With ``leave`` (static) a failed participant leaves instead: the phase
    fails (with the same codes) only when fewer than ``min_left`` participants
    are still alive."""
    grounded = jnp.any(world_state.sliders.grounded & participants)
    lost = jnp.any(world_state.lost & participants)
    if leave:
        short = jnp.sum(alive(world_state) & participants) < min_left
        grounded, lost = short & grounded, short & lost
    return jnp.where(grounded, int(Failure.GROUNDED), jnp.where(lost, int(Failure.LOST), int(Failure.NONE))).astype(jnp.int32)


def combine_failure(*codes) -> jnp.ndarray:
    """The first non-zero failure code of ``codes`` (int32 scalar)."""
    out = jnp.asarray(0, jnp.int32)
    for c in reversed(codes):
        c = jnp.asarray(c, jnp.int32)
        out = jnp.where(c != 0, c, out)
    return out


def team_reward(value, n_agents: int) -> jnp.ndarray:
    """Broadcast a scalar team reward to ``(A,)``."""
    return jnp.broadcast_to(value, (n_agents,))
