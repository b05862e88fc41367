"""Formation keeping: participants hold offsets in a (possibly moving,
rotating) formation frame, RMS error below a limit, held for a time.

The formation frame has origin ``c(t)`` and rotation ``phi(t)``:

* ``reference = "centre"``: ``c(t) = centre_m + velocity_m_s t``,
  ``phi(t) = rotation_deg + rotation_rate_deg_s t`` (``t``: phase time); or,
  with a ``path`` (:mod:`formation.tasks.paths`), the path flown from
  ``(centre_m, rotation_deg)``;
* ``reference = "leader"``: ``c(t)`` is the leader's position and ``phi(t)``
  its heading (the leader's own offset is ignored). The leader is given the
  frame's trajectory to fly: the ``"centre"`` trajectory above (its heading
  ``rotation_deg + rotation_rate_deg_s t``, so a rotation is applied once, by
  the leader's heading), or, with a ``path``, the path flown from the
  leader's pose at the phase start.

Agent ``i``'s slot is ``d_i(t) = c(t) + R(phi(t)) o_i`` with ``o_i =
offsets_m[name]``; its reference heading is ``phi(t) + heading_deg`` (the
followers'; the leader flies the frame's heading).

Metrics: ``rms_error_m`` = sqrt(mean |p_i - d_i|^2) over the participants
(the leader excluded in leader mode) and ``max_error_m``. Success:
``rms_error_m <= rms_limit_m`` held for ``hold_s`` (and, with a path, the
path flown to its end). Failure: a participant grounds or is lost
(``agent_failure = "team"``, the default), or, with ``agent_failure =
"leave"``, the failed participant leaves and the others keep their slots (the
metrics are over the ones left): the phase fails only when the leader fails
(its pose is the frame) or no participant whose error counts is left.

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
from formation.tasks.base import TaskStep, Task, alive, budget_failure, combine_failure, hold_context, parse_agent_failure, team_reward
from formation.tasks.common import agent_index
from formation.tasks.paths import HEADING_MODES, Path, evaluate, parse_path, total_duration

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
    "path",
    "path_heading",
    "agent_failure",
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
    path: Path | None = None
    agent_failure: str = "team"


@pytree_dataclass
class FormationState:
    """``held_s``: time the criterion has held; ``hold_pose``: non-participants'
    poses; ``start_pose``: ``(3,)`` where the frame's trajectory starts (the
    leader's pose at the phase start, or ``centre_m`` and ``rotation_deg``)."""

    held_s: jnp.ndarray
    hold_pose: jnp.ndarray
    start_pose: jnp.ndarray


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
    path = None
    if "path" in raw:
        for f in ("velocity_m_s", "rotation_rate_deg_s") + (("centre_m", "rotation_deg") if mode == "leader" else ()):
            if f in raw:
                why = "the path starts at the leader's pose" if f in ("centre_m", "rotation_deg") else "the path sets the motion"
                where.key(f).fail(raw[f], f"not with a path ({why})")
        heading = string(where.key("path_heading"), raw.get("path_heading", "fixed"), choices=HEADING_MODES)
        path = parse_path(where.key("path"), raw["path"], heading, size)
    elif "path_heading" in raw:
        where.key("path_heading").fail(raw["path_heading"], "only with a path")
    return FormationCriteria(
        path=path,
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
        agent_failure=parse_agent_failure(where, raw),
    )


def _static_start(c, dtype):
    return jnp.asarray([c.centre_m[0], c.centre_m[1], c.rotation_rad], dtype)


def _trajectory(c, start_pose, t, dtype):
    """The frame's own trajectory (what the centre, or the leader, flies) at phase time ``t``:
    origin, velocity, acceleration, rotation, rate, angular acceleration."""
    if c.path is not None:
        return evaluate(c.path, start_pose.astype(dtype), t)
    vel = jnp.asarray(c.velocity_m_s, dtype)
    centre = jnp.asarray(c.centre_m, dtype) + vel * t
    phi = jnp.asarray(c.rotation_rad + c.rotation_rate_rad_s * t, dtype)
    zero2, zero = jnp.zeros((2,), dtype), jnp.zeros((), dtype)
    return centre, vel, zero2, phi, jnp.asarray(c.rotation_rate_rad_s, dtype), zero


def _frame(c, ws, t, start_pose, dtype):
    """Formation frame origin, velocity, acceleration, rotation, rate and angular acceleration at phase time ``t``."""
    if c.reference == "leader":
        # The frame is carried by the leader: its pose, rates; its acceleration
        # is not measured (0). Its heading is the frame's rotation: rotation_deg
        # is in the leader's reference heading, not added again here.
        sl = ws.sliders.state[c.leader]
        zero2, zero = jnp.zeros((2,), dtype), jnp.zeros((), dtype)
        return sl[:2], dynamics.inertial_velocity(sl), zero2, sl[2], sl[5], zero
    return _trajectory(c, start_pose, t, dtype)


def slots(c, ws, t, start_pose=None):
    """``(A, 2)`` slot positions, their velocities, rotated offsets and rates, the
    frame's rotation, rate, and ``(A, 2)`` slot accelerations.

    ``start_pose``: the task state's (needed with a path in ``"centre"``
    mode; default: ``centre_m`` and ``rotation_deg``).
    """
    dtype = ws.sliders.state.dtype
    start_pose = _static_start(c, dtype) if start_pose is None else start_pose
    centre, vel, acc, phi, omega, alpha = _frame(c, ws, t, start_pose, dtype)
    o = jnp.asarray(c.offsets_m, dtype)
    cph, sph = jnp.cos(phi), jnp.sin(phi)
    ro = jnp.stack([cph * o[:, 0] - sph * o[:, 1], sph * o[:, 0] + cph * o[:, 1]], axis=-1)
    perp = jnp.stack([-ro[:, 1], ro[:, 0]], axis=-1)
    rate = omega * perp
    slot_acc = acc + alpha * perp - omega**2 * ro
    return centre + ro, vel + rate, ro, rate, phi, omega, slot_acc


def _error_mask(c, a):
    return jnp.asarray([(i in c.agents) and i != c.leader for i in range(a)], bool)


def init(c, wp, ws):
    s = ws.sliders.state
    start = s[c.leader, :3] if c.reference == "leader" else _static_start(c, s.dtype)
    return FormationState(held_s=jnp.zeros((), s.dtype), hold_pose=s[:, :3], start_pose=start)


def step(c, ts, wp, ws, events, phase_time_s):
    s = ws.sliders.state
    a = s.shape[0]
    d = slots(c, ws, phase_time_s, ts.start_pose)[0]
    leave = c.agent_failure == "leave"
    m = _error_mask(c, a) & alive(ws) if leave else _error_mask(c, a)  # the ones who left keep no slot
    err2 = jnp.where(m, jnp.sum((s[:, :2] - d) ** 2, axis=-1), 0.0)
    rms = jnp.sqrt(jnp.sum(err2) / jnp.maximum(jnp.sum(m), 1))
    mx = jnp.sqrt(jnp.max(err2))
    ok = rms <= c.rms_limit_m
    held = jnp.where(ok, ts.held_s + wp.slider.timing.control_dt_s, 0.0)
    success = ok & (held >= c.hold_s - 1e-6)
    if c.path is not None:
        success = success & (phase_time_s >= total_duration(c.path, ts.start_pose) - 1e-6)
    mask = jnp.asarray([i in c.agents for i in range(a)], bool)
    if leave:  # the leader carries the frame: its failure is the team's
        lead = jnp.arange(a) == c.leader
        failure = combine_failure(budget_failure(ws, lead), budget_failure(ws, _error_mask(c, a), leave=True, min_left=1))
    else:
        failure = budget_failure(ws, mask)
    r = -(rms / c.rms_limit_m) + jnp.where(success, 10.0, 0.0) - jnp.where(failure != 0, 10.0, 0.0)
    return ts.replace(held_s=held), TaskStep(
        success=success, failure=failure, reward=team_reward(r, a), metrics={"rms_error_m": rms, "max_error_m": mx}
    )


def reference(c, ts, wp, ws, phase_time_s):
    s = ws.sliders.state
    a = s.shape[0]
    dtype = s.dtype
    d, dv, ro, rate, phi, omega, da = slots(c, ws, phase_time_s, ts.start_pose)
    part = jnp.asarray([i in c.agents for i in range(a)], bool)
    heading = phi + c.heading_rad
    pose = jnp.concatenate([d, jnp.broadcast_to(heading, (a,))[:, None]], axis=-1)
    vel = jnp.concatenate([dv, jnp.broadcast_to(omega, (a,))[:, None]], axis=-1)
    acc = jnp.concatenate([da, jnp.zeros((a, 1), dtype)], axis=-1)
    if c.reference == "leader":
        # The leader flies the frame's trajectory itself (its heading is the frame's rotation).
        lc, lv, la, lphi, lomega, lalpha = _trajectory(c, ts.start_pose, phase_time_s, dtype)
        pose = pose.at[c.leader].set(jnp.concatenate([lc, lphi[None]]))
        vel = vel.at[c.leader].set(jnp.concatenate([lv, lomega[None]]))
        acc = acc.at[c.leader].set(jnp.concatenate([la, lalpha[None]]))
    elif c.path is not None:
        acc = acc.at[:, 2].set(jnp.broadcast_to(_trajectory(c, ts.start_pose, phase_time_s, dtype)[5], (a,)))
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
