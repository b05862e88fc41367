"""Docking approach along the target's port axis, slowing to the contact speed.

The chaser sees its partner (``ctx.partner``) in a neighbour slot: relative
position ``rho``, relative heading ``dpsi`` and relative velocity ``nu``, all in
its own body axes. In those axes

* the target's port is at ``P_t = rho + r_t u(dpsi + a_t)``, its axis (outward
  normal) is ``n = u(dpsi + a_t)``;
* the chaser's port is at ``P_c = r_c u(a_c)``; docked means ``P_c = P_t`` with
  the chaser's port axis ``u(a_c) = -n``.

With the port gap ``g = P_c - P_t`` split into an axial part ``d = g . n`` and a
lateral part ``l = g . n_perp``, the guidance asks for a lateral speed
``-sat(k_lateral l)`` and, once inside the approach corridor (``|l| <= corridor_m +
corridor_slope d`` and the heading error below ``corridor_heading_rad``), an
axial speed ``-max(contact_speed, min(max_speed, k_axial d))``; outside the
corridor it stops closing (and backs off to ``hold_distance_m`` if nearer). A velocity
loop (gain ``k_velocity``) turns the speed error into a force. The heading loop
turns ``u(a_c)`` onto ``-n``. The port tracks a moving, rotating target: with the target's yaw rate ``w_t``
(own gyro plus the Kalman filter's relative-heading rate,
:mod:`formation.controllers.estimator`) and the own rate ``w_c``, the gap
changes at ``g' = -nu + w_c r_c perp(u(a_c)) - w_t r_t perp(n)`` and the desired
``g'`` carries the port frame's rotation ``w_t perp(g)`` as feedforward; the
heading loop damps the rate relative to the target (reference rate ``w_t``), so
a spinning port leaves no steady heading lag (the stateless loop left
``2 zeta w_t / omega``: 0.1 rad at 3 deg/s, the whole heading corridor).
With ``integral_rate_1_s > 0`` the velocity loop is PI: a steady unknown force
``F`` (a stuck-open valve 3 % stronger than the allocator believes: 0.02 N)
otherwise leaves a speed error ``F / (m k_velocity)`` (6 mm/s) and, through
the lateral loop, a lateral offset of ``F / (m k_velocity k_lateral)`` (1 cm),
wider than the 8 mm corridor at the port: the chaser waits outside it.
"""

from __future__ import annotations

import jax.numpy as jnp

from formation.controllers import estimator
from formation.controllers.base import Gain, Policy, attitude_torque, clip_norm, common_limits, saturate_wrench, wrap
from formation.params import PAPER_DIAMETER_M


def _u(a):
    return jnp.stack([jnp.cos(a), jnp.sin(a)])


def _perp(v):
    return jnp.stack([-v[1], v[0]])


def _docking(gains, obs, ctx, extra, est):
    slot = obs.neighbour_mask & (obs.neighbour_index == ctx.partner)
    seen = jnp.any(slot)
    w = slot.astype(obs.neighbour_position_m.dtype)
    n_w = jnp.maximum(jnp.sum(w), 1.0)
    rho = jnp.sum(w[:, None] * obs.neighbour_position_m, axis=0) / n_w
    nu = jnp.sum(w[:, None] * obs.neighbour_velocity_m_s, axis=0) / n_w
    dpsi = jnp.sum(w * obs.neighbour_heading_rad) / n_w
    r_port = gains["port_radius_m"]
    n = _u(dpsi + ctx.partner_port_angle_rad)
    n_perp = jnp.stack([-n[1], n[0]])
    gap = r_port * _u(ctx.port_angle_rad) - (rho + r_port * n)
    d_ax = gap @ n
    d_lat = gap @ n_perp
    # Heading error: own port axis versus -n, in own body axes.
    e_head = wrap(ctx.port_angle_rad - (dpsi + ctx.partner_port_angle_rad + jnp.pi))
    corridor = (jnp.abs(d_lat) <= gains["corridor_m"] + gains["corridor_slope"] * jnp.maximum(d_ax, 0.0)) & (
        jnp.abs(e_head) <= gains["corridor_heading_rad"]
    )
    v_close = jnp.maximum(gains["contact_speed_m_s"], jnp.minimum(gains["max_speed_m_s"], gains["k_axial"] * d_ax))
    # Outside the corridor: stop closing, and back off to hold_distance_m if nearer.
    v_hold = jnp.clip(gains["k_axial"] * (gains["hold_distance_m"] - d_ax), 0.0, gains["max_speed_m_s"])
    v_ax = jnp.where(corridor, -v_close, v_hold)
    v_lat = -jnp.clip(gains["k_lateral"] * d_lat, -gains["max_speed_m_s"], gains["max_speed_m_s"])
    # Target yaw rate: own gyro + the filtered relative-heading rate (0 if the
    # partner was never seen; feedforward_rate = 0 turns the port tracking off).
    ff = gains["feedforward_rate"]
    w_c = obs.velocity[2]
    w_t = ff * (w_c + est.rel_x[jnp.clip(ctx.partner, 0, None), 2, 1])
    gdot_des = v_ax * n + v_lat * n_perp + w_t * _perp(gap)
    gdot = -nu + ff * (w_c * r_port * _perp(_u(ctx.port_angle_rad)) - w_t * r_port * _perp(n))
    # PI velocity loop: the integral of the gap-rate error (own body axes, where a
    # stuck or mis-scaled valve pushes) cancels a steady unknown force; it runs
    # while the partner is seen and the phase is active, clipped (anti-windup).
    e_v = gdot_des - gdot
    lam = gains["integral_rate_1_s"]
    lim = gains["max_integral_accel_m_s2"] / jnp.maximum(gains["k_velocity"] * lam, 1e-12)
    run = ctx.active & seen & (lam > 0)
    integ = extra.at[:2].set(jnp.where(run, jnp.clip(extra[:2] + gains["control_dt_s"] * e_v, -lim, lim), extra[:2]))
    a = gains["k_velocity"] * (e_v + lam * integ[:2])
    force = clip_norm(gains["mass_kg"] * a, gains["max_force_n"])
    torque = attitude_torque(gains, e_head, w_c, 0.0, w_t, 0.0, gains["heading_omega_rad_s"], 1.0, gains["max_yaw_rate_rad_s"])
    wrench = saturate_wrench(gains, force, torque)
    return jnp.where(ctx.active & seen, wrench, 0.0), integ


docking_init, docking_step, docking_act = estimator.stateful(_docking)


DOCKING_APPROACH = Policy(
    name="docking_approach",
    output="wrench",
    summary="chaser approach along the target's port axis from relative sensing, slowing to the contact speed",
    gains={
        "contact_speed_m_s": Gain(0.02, "closing speed kept until contact, m/s", lo=0.0, lo_open=True),
        "max_speed_m_s": Gain(0.08, "largest closing speed far out, m/s", lo=0.0, lo_open=True),
        "k_axial": Gain(0.15, "axial speed per metre of gap, 1/s", lo=0.0, lo_open=True),
        "k_lateral": Gain(0.6, "lateral speed per metre of offset, 1/s", lo=0.0, lo_open=True),
        "k_velocity": Gain(0.8, "velocity-loop gain, 1/s", lo=0.0, lo_open=True),
        "corridor_m": Gain(0.008, "lateral half-width of the approach corridor at the port, m", lo=0.0),
        "corridor_slope": Gain(0.15, "growth of the corridor half-width per metre of axial gap", lo=0.0),
        "corridor_heading_rad": Gain(0.1, "largest heading error to close in, rad", lo=0.0, lo_open=True),
        "hold_distance_m": Gain(0.05, "outside the corridor the chaser stops closing, and backs off to this gap if nearer, m", lo=0.0),
        "heading_omega_rad_s": Gain(1.0, "heading natural frequency (critically damped), rad/s", lo=0.0, lo_open=True),
        "max_yaw_rate_rad_s": Gain(0.3, "largest yaw rate on the way, rad/s", lo=0.0, lo_open=True),
        "port_radius_m": Gain(PAPER_DIAMETER_M / 2, "distance of the ports from the centres (the disc rim), m", lo=0.0, lo_open=True),
        "integral_rate_1_s": Gain(0.0, "integral gain of the velocity loop over k_velocity, 1/s (PI: a = k_velocity (e + this int e dt)); 0: off", lo=0.0),
        "max_integral_accel_m_s2": Gain(0.02, "largest acceleration of the integral term, m/s^2 (0.09 N: 13 % of a valve's 0.7 N)", lo=0.0),
        "feedforward_rate": Gain(1.0, "1: track the port's rotation (target rate feedforward, rate damped relative to the target); 0: the absolute-rate loop", lo=0.0, hi=1.0),
        # Off by default: on the filtered observation docking_v1 drops from
        # 100 % to 90 % (hard docks, 200 runs); the filter still runs for the
        # target's rate.
        **estimator.gains(use=0.0),
        **common_limits(),
    },
    act=docking_act,
    init=docking_init,
    step=docking_step,
)
