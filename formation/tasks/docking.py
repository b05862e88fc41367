"""Docking: the chaser's port meets the target's port.

Ports sit on the disc rim: a port at angle ``a`` (deg in files, from X_B) is at
``r u(a)`` in the body frame, ``u(a) = (cos a, sin a)``, with its axis along
``u(a)`` (outward). Docked means the two ports coincide with opposite axes.

Per step (true state): ``port_distance_m`` between the two port points,
``angle_error_deg`` = wrap(chaser port axis - (target port axis + 180 deg)),
``cone_angle_deg`` between the target's port axis and the line from its port
to the chaser's centre, ``speed_m_s`` the relative speed of the centres.

*Contact* is a contact impulse between chaser and target in the step, or a
centre distance within ``r_c + r_t + contact_margin_m``. At contact the dock
succeeds if ``port_distance_m <= position_tol_m``, ``|angle_error| <=
angle_tol_deg``, ``cone_angle <= cone_half_angle_deg`` and the relative speed
(the larger of the step's start and end: the bounce hides the impact speed)
``<= speed_tol_m_s``, and, where set (each off by default, so files keep their
meaning), at the ports: the speed of the chaser's port point relative to the
target's, rotation included (``v + omega x r_port`` of each),
``<= port_speed_tol_m_s``; its part perpendicular to the target's port axis
``<= lateral_speed_tol_m_s``; the relative yaw rate ``<= rate_tol_deg_s``
(each the larger of the step's start and end, as the centres' speed). Any
other contact is a *hard dock* failure. A grounded or lost participant fails
the phase; with ``agent_failure = "leave"`` only the chaser's or the target's
does (a dock needs both), and any other participant leaves.

The chaser-target touch of a successful dock is the capture
(``Task.capture``): no contact event and no collision
(:mod:`formation.tasks.contact`). With ``latch = true`` the pair is welded
on success and flies on as one rigid body (:mod:`formation.world.latch`).

Reference: the chaser is given the docked pose computed from the target's
current pose (so a pose tracker could dock, without the cone guarantee), the
target and everyone else their pose at the phase start (station keeping).

Reward (team, per step): ``-(port_distance / initial port distance) -
|angle_error| / 180 deg``, ``+10`` on success, ``-10`` on failure.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from formation import dynamics
from formation.pytree import pytree_dataclass
from formation.errors import Where, boolean, check_table, number
from formation.tasks.base import Failure, TaskStep, Task, budget_failure, combine_failure, hold_context, parse_agent_failure, team_reward
from formation.tasks.common import agent_index
from formation.world.sensing import wrap_angle

FIELDS = (
    "chaser",
    "target",
    "chaser_port_deg",
    "target_port_deg",
    "position_tol_m",
    "angle_tol_deg",
    "speed_tol_m_s",
    "cone_half_angle_deg",
    "contact_margin_m",
    "port_speed_tol_m_s",
    "lateral_speed_tol_m_s",
    "rate_tol_deg_s",
    "latch",
    "agent_failure",
)


METRICS = (
    "port_distance_m",
    "angle_error_deg",
    "cone_angle_deg",
    "speed_m_s",
    "port_speed_m_s",
    "lateral_speed_m_s",
    "rate_deg_s",
    "contact",
)


@dataclasses.dataclass(frozen=True)
class DockingCriteria:
    agents: tuple[int, ...]
    chaser: int
    target: int
    chaser_port_rad: float
    target_port_rad: float
    position_tol_m: float
    angle_tol_rad: float
    speed_tol_m_s: float
    cone_half_angle_rad: float
    contact_margin_m: float
    port_speed_tol_m_s: float = math.inf
    lateral_speed_tol_m_s: float = math.inf
    rate_tol_rad_s: float = math.inf
    latch: bool = False
    agent_failure: str = "team"


@pytree_dataclass
class DockingState:
    hold_pose: jnp.ndarray
    prev_speed_m_s: jnp.ndarray
    initial_distance_m: jnp.ndarray
    prev_port_m_s: jnp.ndarray  # (port speed, lateral speed, |rate|) at the last step


def parse(where: Where, raw: dict, ctx, agents):
    check_table(where, raw, FIELDS, required=("chaser", "target"))
    chaser = agent_index(where.key("chaser"), raw["chaser"], ctx)
    target = agent_index(where.key("target"), raw["target"], ctx)
    if chaser == target:
        where.key("target").fail(raw["target"], "must differ from the chaser")
    for role, idx in (("chaser", chaser), ("target", target)):
        if idx not in agents:
            where.key(role).fail(raw[role], "must be one of the phase's agents")
    deg = math.radians
    return DockingCriteria(
        agents=agents,
        chaser=chaser,
        target=target,
        chaser_port_rad=deg(number(where.key("chaser_port_deg"), raw.get("chaser_port_deg", 0.0), lo=-360.0, hi=360.0)),
        target_port_rad=deg(number(where.key("target_port_deg"), raw.get("target_port_deg", 0.0), lo=-360.0, hi=360.0)),
        position_tol_m=number(where.key("position_tol_m"), raw.get("position_tol_m", 0.03), lo=0.0, lo_open=True),
        angle_tol_rad=deg(number(where.key("angle_tol_deg"), raw.get("angle_tol_deg", 10.0), lo=0.0, hi=180.0, lo_open=True)),
        speed_tol_m_s=number(where.key("speed_tol_m_s"), raw.get("speed_tol_m_s", 0.05), lo=0.0, lo_open=True),
        cone_half_angle_rad=deg(
            number(where.key("cone_half_angle_deg"), raw.get("cone_half_angle_deg", 20.0), lo=0.0, hi=90.0, lo_open=True)
        ),
        contact_margin_m=number(where.key("contact_margin_m"), raw.get("contact_margin_m", 0.005), lo=0.0),
        port_speed_tol_m_s=_tol(where, raw, "port_speed_tol_m_s"),
        lateral_speed_tol_m_s=_tol(where, raw, "lateral_speed_tol_m_s"),
        rate_tol_rad_s=math.radians(_tol(where, raw, "rate_tol_deg_s")),
        latch=boolean(where.key("latch"), raw.get("latch", False)),
        agent_failure=parse_agent_failure(where, raw),
    )


def _tol(where, raw, name):
    """An optional tolerance (absent: not checked, ``inf``)."""
    return number(where.key(name), raw[name], lo=0.0, lo_open=True) if name in raw else math.inf


def _u(a):
    return jnp.stack([jnp.cos(a), jnp.sin(a)], axis=-1)


def port_motion(c, wp, state6):
    """``(3,)`` at the ports: the speed of the chaser's port point relative to
    the target's (each ``v + omega x r_port``, so the rotation counts), its
    lateral part (perpendicular to the target's port axis), m/s, and the
    relative yaw rate ``|r_c - r_t|``, rad/s."""
    r = wp.slider.platform.radius_m
    sc, st = state6[c.chaser], state6[c.target]
    oc = r[c.chaser] * _u(sc[2] + c.chaser_port_rad)
    nt = _u(st[2] + c.target_port_rad)
    ot = r[c.target] * nt

    def at_port(s, o):  # v + omega x o, inertial
        return dynamics.inertial_velocity(s) + s[5] * jnp.stack([-o[1], o[0]])

    rel = at_port(sc, oc) - at_port(st, ot)
    along = rel @ nt
    lateral = rel - along * nt
    return jnp.stack([jnp.sqrt(jnp.sum(rel * rel)), jnp.sqrt(jnp.sum(lateral * lateral)), jnp.abs(sc[5] - st[5])])


def geometry(c, wp, state6):
    """Port distance, angle error, cone angle, relative speed, centre distance."""
    r = wp.slider.platform.radius_m
    sc, st = state6[c.chaser], state6[c.target]
    pc, pt = sc[:2], st[:2]
    nc = _u(sc[2] + c.chaser_port_rad)
    nt = _u(st[2] + c.target_port_rad)
    port_c = pc + r[c.chaser] * nc
    port_t = pt + r[c.target] * nt
    dist = jnp.sqrt(jnp.sum((port_c - port_t) ** 2))
    angle = wrap_angle(sc[2] + c.chaser_port_rad - (st[2] + c.target_port_rad + math.pi))
    to_c = pc - port_t
    cos_cone = (to_c @ nt) / jnp.sqrt(jnp.sum(to_c * to_c) + 1e-12)
    cone = jnp.arccos(jnp.clip(cos_cone, -1.0, 1.0))
    vc, vt = dynamics.inertial_velocity(sc), dynamics.inertial_velocity(st)
    speed = jnp.sqrt(jnp.sum((vc - vt) ** 2))
    centres = jnp.sqrt(jnp.sum((pc - pt) ** 2))
    return dist, angle, cone, speed, centres


def init(c, wp, ws):
    s = ws.sliders.state
    dist, _, _, speed, _ = geometry(c, wp, s)
    return DockingState(
        hold_pose=s[:, :3], prev_speed_m_s=speed, initial_distance_m=jnp.maximum(dist, 1e-3), prev_port_m_s=port_motion(c, wp, s)
    )


def step(c, ts, wp, ws, events, phase_time_s):
    s = ws.sliders.state
    a = s.shape[0]
    mask = jnp.asarray([i in c.agents for i in range(a)], bool)
    dist, angle, cone, speed, centres = geometry(c, wp, s)
    r = wp.slider.platform.radius_m
    contact = events.collided_with[c.chaser, c.target] | (centres <= r[c.chaser] + r[c.target] + c.contact_margin_m)
    impact = jnp.maximum(ts.prev_speed_m_s, speed)
    port = port_motion(c, wp, s)
    port_impact = jnp.maximum(ts.prev_port_m_s, port)  # as the centres: the bounce hides the impact
    within = (
        (dist <= c.position_tol_m)
        & (jnp.abs(angle) <= c.angle_tol_rad)
        & (cone <= c.cone_half_angle_rad)
        & (impact <= c.speed_tol_m_s)
        & (port_impact[0] <= c.port_speed_tol_m_s)
        & (port_impact[1] <= c.lateral_speed_tol_m_s)
        & (port_impact[2] <= c.rate_tol_rad_s)
    )
    success = contact & within
    hard = jnp.where(contact & ~within, int(Failure.HARD_DOCK), 0)
    if c.agent_failure == "leave":  # the pair fails the dock; a bystander leaves
        mask = (jnp.arange(a) == c.chaser) | (jnp.arange(a) == c.target)
    failure = combine_failure(budget_failure(ws, mask), hard)
    rew = -(dist / ts.initial_distance_m) - jnp.abs(angle) / math.pi
    rew = rew + jnp.where(success, 10.0, 0.0) - jnp.where(failure != 0, 10.0, 0.0)
    metrics = {
        "port_distance_m": dist,
        "angle_error_deg": jnp.degrees(angle),
        "cone_angle_deg": jnp.degrees(cone),
        "speed_m_s": speed,
        "port_speed_m_s": port[0],
        "lateral_speed_m_s": port[1],
        "rate_deg_s": jnp.degrees(port[2]),
        "contact": contact,
    }
    return ts.replace(prev_speed_m_s=speed, prev_port_m_s=port), TaskStep(success=success, failure=failure, reward=team_reward(rew, a), metrics=metrics)


def reference(c, ts, wp, ws, phase_time_s):
    s = ws.sliders.state
    r = wp.slider.platform.radius_m
    st = s[c.target]
    nt = _u(st[2] + c.target_port_rad)
    port_t = st[:2] + r[c.target] * nt
    docked_xy = port_t + r[c.chaser] * nt
    docked_theta = wrap_angle(st[2] + c.target_port_rad + math.pi - c.chaser_port_rad)
    pose = ts.hold_pose.at[c.chaser].set(jnp.concatenate([docked_xy, docked_theta[None]]))
    ctx = hold_context(ws, phase_time_s, pose)
    dtype = s.dtype
    partner = ctx.partner.at[c.chaser].set(c.target).at[c.target].set(c.chaser)
    port = ctx.port_angle_rad.at[c.chaser].set(jnp.asarray(c.chaser_port_rad, dtype)).at[c.target].set(c.target_port_rad)
    pport = ctx.partner_port_angle_rad.at[c.chaser].set(jnp.asarray(c.target_port_rad, dtype)).at[c.target].set(c.chaser_port_rad)
    return ctx.replace(partner=partner, port_angle_rad=port, partner_port_angle_rad=pport)


TASK = Task(
    name="docking",
    summary="the chaser's port meets the target's within position/angle/speed tolerances, inside the approach cone",
    fields=FIELDS,
    metric_names=METRICS,
    parse=parse,
    init=init,
    step=step,
    reference=reference,
    capture=lambda c: (c.chaser, c.target, c.latch),
)
