"""Formation keeping: participants hold offsets in a (possibly moving,
rotating) formation frame, RMS error below a limit, held for a time.

The formation frame has origin ``c(t)`` and rotation ``phi(t)``:

* ``reference = "centre"``: ``c(t) = centre_m + velocity_m_s t``,
  ``phi(t) = rotation_deg + rotation_rate_deg_s t`` (``t``: phase time);
* ``reference = "leader"``: ``c(t)`` is the leader's position and ``phi(t)`` its
  heading plus ``rotation_deg`` (the leader's own offset is ignored; it is
  given the ``"centre"`` trajectory to fly).

Agent ``i``'s slot is ``d_i(t) = c(t) + R(phi(t)) o_i`` with ``o_i =
offsets_m[name]``; its reference heading is ``phi(t) + heading_deg``.

Metrics: ``rms_error_m`` = sqrt(mean |p_i - d_i|^2) over the participants
(the leader excluded in leader mode) and ``max_error_m``. Success:
``rms_error_m <= rms_limit_m`` held for ``hold_s``. Failure: a participant
grounds or is lost.

Reward (team, per step): ``-(rms_error / rms_limit)``, ``+10`` on success,
``-10`` on failure.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from formation import dynamics
from formation.pytree import pytree_dataclass
from formation.errors import Where, array, check_table, number, string
from formation.tasks.base import TaskStep, Task, budget_failure, hold_context, team_reward
from formation.tasks.common import agent_index

FIELDS = (
    "reference",
    "leader",
    "offsets_m",
    "centre_m",
    "velocity_m_s",
    "rotation_deg",
    "rotation_rate_deg_s",
    "heading_deg",
    "rms_limit_m",
    "hold_s",
)


@dataclasses.dataclass(frozen=True)
class FormationCriteria:
    agents: tuple[int, ...]
    reference: str
    leader: int
    offsets_m: tuple[tuple[float, float], ...]  # (A,) (zeros for non-participants)
    centre_m: tuple[float, float]
    velocity_m_s: tuple[float, float]
    rotation_rad: float
    rotation_rate_rad_s: float
    heading_rad: float
    rms_limit_m: float
    hold_s: float


@pytree_dataclass
class FormationState:
    held_s: jnp.ndarray
    hold_pose: jnp.ndarray


def _pair(where, raw):
    array(where, raw, length=2)
    return (number(where.index(0), raw[0]), number(where.index(1), raw[1]))


def parse(where: Where, raw: dict, ctx, agents):
    check_table(where, raw, FIELDS, required=("offsets_m", "rms_limit_m"))
    mode = string(where.key("reference"), raw.get("reference", "centre"), choices=("centre", "leader"))
    leader = -1
    if mode == "leader":
        if "leader" not in raw:
            where.key("leader").missing()
        leader = agent_index(where.key("leader"), raw["leader"], ctx)
        if leader not in agents:
            where.key("leader").fail(raw["leader"], "must be one of the phase's agents")
    elif "leader" in raw:
        where.key("leader").fail(raw["leader"], 'only with reference = "leader"')
    w_off = where.key("offsets_m")
    table = check_table(w_off, raw["offsets_m"], ctx.agent_names)
    offsets = [(0.0, 0.0)] * len(ctx.agent_names)
    for name, value in table.items():
        i = ctx.agent_names.index(name)
        if i not in agents:
            w_off.key(name).fail(value, "is not one of the phase's agents")
        offsets[i] = _pair(w_off.key(name), value)
    for i in agents:
        if ctx.agent_names[i] not in table and i != leader:
            w_off.key(ctx.agent_names[i]).missing()
    size = ctx.table_size_m
    centre = _pair(where.key("centre_m"), raw.get("centre_m", [size[0] / 2, size[1] / 2]))
    for k in range(2):
        if not (0.0 <= centre[k] <= size[k]):
            where.key("centre_m").index(k).fail(centre[k], f"must be on the table [0, {size[k]:g}]")
    return FormationCriteria(
        agents=agents,
        reference=mode,
        leader=leader,
        offsets_m=tuple(offsets),
        centre_m=centre,
        velocity_m_s=_pair(where.key("velocity_m_s"), raw.get("velocity_m_s", [0.0, 0.0])),
        rotation_rad=math.radians(number(where.key("rotation_deg"), raw.get("rotation_deg", 0.0))),
        rotation_rate_rad_s=math.radians(number(where.key("rotation_rate_deg_s"), raw.get("rotation_rate_deg_s", 0.0), lo=-90.0, hi=90.0)),
        heading_rad=math.radians(number(where.key("heading_deg"), raw.get("heading_deg", 0.0))),
        rms_limit_m=number(where.key("rms_limit_m"), raw["rms_limit_m"], lo=0.0, lo_open=True),
        hold_s=number(where.key("hold_s"), raw.get("hold_s", 0.0), lo=0.0),
    )


def _frame(c, ws, t, dtype):
    """Formation frame origin, velocity, rotation and rate at phase time ``t``."""
    centre = jnp.asarray(c.centre_m, dtype) + jnp.asarray(c.velocity_m_s, dtype) * t
    vel = jnp.asarray(c.velocity_m_s, dtype)
    phi = c.rotation_rad + c.rotation_rate_rad_s * t
    omega = jnp.asarray(c.rotation_rate_rad_s, dtype)
    if c.reference == "leader":
        sl = ws.sliders.state[c.leader]
        centre = sl[:2]
        vel = dynamics.inertial_velocity(sl)
        phi = sl[2] + c.rotation_rad
        omega = sl[5]
    return centre, vel, jnp.asarray(phi, dtype), omega


def slots(c, ws, t):
    """``(A, 2)`` slot positions, their velocities, rotated offsets and rates."""
    dtype = ws.sliders.state.dtype
    centre, vel, phi, omega = _frame(c, ws, t, dtype)
    o = jnp.asarray(c.offsets_m, dtype)
    cph, sph = jnp.cos(phi), jnp.sin(phi)
    ro = jnp.stack([cph * o[:, 0] - sph * o[:, 1], sph * o[:, 0] + cph * o[:, 1]], axis=-1)
    rate = omega * jnp.stack([-ro[:, 1], ro[:, 0]], axis=-1)
    return centre + ro, vel + rate, ro, rate, phi, omega


def _error_mask(c, a):
    return jnp.asarray([(i in c.agents) and i != c.leader for i in range(a)], bool)


def init(c, wp, ws):
    s = ws.sliders.state
    return FormationState(held_s=jnp.zeros((), s.dtype), hold_pose=s[:, :3])


def step(c, ts, wp, ws, events, phase_time_s):
    s = ws.sliders.state
    a = s.shape[0]
    d, _, _, _, _, _ = slots(c, ws, phase_time_s)
    m = _error_mask(c, a)
    err2 = jnp.where(m, jnp.sum((s[:, :2] - d) ** 2, axis=-1), 0.0)
    rms = jnp.sqrt(jnp.sum(err2) / max(1, sum(1 for i in range(a) if (i in c.agents and i != c.leader))))
    mx = jnp.sqrt(jnp.max(err2))
    ok = rms <= c.rms_limit_m
    held = jnp.where(ok, ts.held_s + wp.slider.timing.control_dt_s, 0.0)
    success = ok & (held >= c.hold_s - 1e-6)
    mask = jnp.asarray([i in c.agents for i in range(a)], bool)
    failure = budget_failure(ws, mask)
    r = -(rms / c.rms_limit_m) + jnp.where(success, 10.0, 0.0) - jnp.where(failure != 0, 10.0, 0.0)
    return ts.replace(held_s=held), TaskStep(
        success=success, failure=failure, reward=team_reward(r, a), metrics={"rms_error_m": rms, "max_error_m": mx}
    )


def reference(c, ts, wp, ws, phase_time_s):
    s = ws.sliders.state
    a = s.shape[0]
    dtype = s.dtype
    d, dv, ro, rate, phi, omega = slots(c, ws, phase_time_s)
    part = jnp.asarray([i in c.agents for i in range(a)], bool)
    heading = phi + c.heading_rad
    pose = jnp.concatenate([d, jnp.broadcast_to(heading, (a,))[:, None]], axis=-1)
    vel = jnp.concatenate([dv, jnp.broadcast_to(omega, (a,))[:, None]], axis=-1)
    acc = jnp.concatenate([-(omega**2) * ro, jnp.zeros((a, 1), dtype)], axis=-1)
    if c.reference == "leader":
        # The leader flies the "centre" trajectory itself.
        cl = jnp.asarray(c.centre_m, dtype) + jnp.asarray(c.velocity_m_s, dtype) * phase_time_s
        lpose = jnp.concatenate([cl, jnp.asarray([c.rotation_rad + c.rotation_rate_rad_s * phase_time_s], dtype)])
        lvel = jnp.concatenate([jnp.asarray(c.velocity_m_s, dtype), jnp.asarray([c.rotation_rate_rad_s], dtype)])
        pose = pose.at[c.leader].set(lpose)
        vel = vel.at[c.leader].set(lvel)
        acc = acc.at[c.leader].set(0.0)
    pose = jnp.where(part[:, None], pose, ts.hold_pose)
    vel = jnp.where(part[:, None], vel, 0.0)
    acc = jnp.where(part[:, None], acc, 0.0)
    ctx = hold_context(ws, phase_time_s, pose)
    offs = jnp.where(part[:, None], ro, 0.0)
    rates = jnp.where(part[:, None], rate, 0.0)
    return ctx.replace(
        ref_velocity=vel,
        ref_accel=acc,
        formation_offset_m=jnp.broadcast_to(offs, (a, a, 2)),
        formation_rate_m_s=jnp.broadcast_to(rates, (a, a, 2)),
        leader=jnp.full((a,), c.leader, jnp.int32),
    )


TASK = Task(
    name="formation",
    summary="hold offsets in a moving/rotating formation frame (centre or leader), RMS error below rms_limit_m for hold_s",
    fields=FIELDS,
    metric_names=("rms_error_m", "max_error_m"),
    parse=parse,
    init=init,
    step=step,
    reference=reference,
)
