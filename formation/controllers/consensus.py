"""Multi-agent controllers from relative sensing: consensus rendezvous and
formation keeping (consensus with offsets, or leader-follower).

The translational loops use only the neighbour slots of the observation:
relative position and velocity in the agent's body axes (the world's
``R(theta_i)^T (p_j - p_i)`` and ``R(theta_i)^T (v_j - v_i)``). A slot's agent
index (``neighbour_index``) stands for the fiducial ID a camera would read; it
is used only to look up the formation offset of that neighbour.
Formation keeping needs the agent's own heading (to rotate the offsets into
its body axes) and, with ``k_anchor > 0``, its own pose (to pin the formation
to the table); rendezvous needs neither. The attitude loops use the own gyro.

Both are stateful: they act on the Kalman-filtered observation of
:mod:`formation.controllers.estimator` (gain ``estimator``; it coasts a
neighbour through dropouts). Formation keeping integrates the error it acts on
(``k_relative e_rel + k_anchor e_abs``) and adds ``integral_rate_1_s`` times the
integral (PID, clipped to ``max_integral_accel_m_s2``, only inside
``integral_zone_m``): a table tilt pushes every slider alike, which the relative
loop cannot see and the anchor alone leaves as ``g tilt / k_anchor`` (0.2 m at
1 mrad with ``k_anchor = 0.05``).
"""

from __future__ import annotations

import jax.numpy as jnp

from formation.controllers import cbf, estimator
from formation.controllers.base import Gain, Policy, attitude_torque, clip_norm, common_limits, rot, saturate_wrench, to_body, to_inertial


def _mean_over(mask, values):
    w = mask.astype(values.dtype)
    n = jnp.maximum(jnp.sum(w), 1.0)
    return jnp.sum(w[:, None] * values, axis=0) / n, jnp.sum(w) > 0


def _rendezvous(gains, obs, ctx, extra, est):
    return _rendezvous_raw(gains, obs, ctx), extra


def _rendezvous_raw(gains, obs, ctx):
    rho = obs.neighbour_position_m  # (K, 2) body axes of self
    nu = obs.neighbour_velocity_m_s
    dist = jnp.sqrt(jnp.sum(rho * rho, axis=-1) + 1e-12)
    # A spring of rest length `spacing_m` to every visible neighbour: attraction
    # far away (consensus), repulsion closer than the spacing (no pile-up).
    spring = ((dist - gains["spacing_m"]) / dist)[:, None] * rho
    s_mean, any_seen = _mean_over(obs.neighbour_mask, spring)
    nu_mean, _ = _mean_over(obs.neighbour_mask, nu)
    kv = gains["k_velocity"]
    v_des = clip_norm((gains["k_position"] / kv) * s_mean, gains["max_speed_m_s"])
    # Own velocity relative to the neighbours' mean is -nu_mean.
    a = kv * (v_des + nu_mean)
    a = jnp.where(any_seen, a, 0.0)
    torque = gains["inertia_kg_m2"] * (-gains["k_yaw_rate"] * obs.velocity[2])
    w = cbf.filter_wrench(gains, obs, saturate_wrench(gains, gains["mass_kg"] * a, torque))
    return jnp.where(ctx.active, w, 0.0)


def _formation(gains, obs, ctx, integ, est):
    theta = obs.pose[2]
    r_i = rot(theta)
    idx = jnp.clip(obs.neighbour_index, 0, None)
    offsets = ctx.formation_offset_m  # (A, 2) inertial, relative to the formation point
    rates = ctx.formation_rate_m_s
    own = ctx.index
    # Relative position error of each slot, inertial: actual - desired.
    delta = obs.neighbour_position_m @ r_i.T  # rows: R_i rho_j
    delta_v = obs.neighbour_velocity_m_s @ r_i.T
    want = offsets[idx] - offsets[own]
    want_v = rates[idx] - rates[own]
    use = obs.neighbour_mask
    use = jnp.where((gains["leader_only"] > 0.5) & (ctx.leader >= 0), use & (obs.neighbour_index == ctx.leader), use)
    use = use & (obs.neighbour_index != own)
    e_rel, any_seen = _mean_over(use, delta - want)  # >0: move that way
    e_rel_v, _ = _mean_over(use, delta_v - want_v)
    kv = gains["k_velocity"]
    a = jnp.where(any_seen, kv * (e_rel_v + clip_norm((gains["k_relative"] / kv) * e_rel, gains["max_speed_m_s"])), 0.0)
    # Anchor to the absolute slot (own pose), for the leader or k_anchor > 0.
    v_own = to_inertial(theta, obs.velocity[:2])
    e_abs = ctx.ref_pose[:2] - obs.pose[:2]
    e_abs_v = ctx.ref_velocity[:2] - v_own
    is_leader = ctx.leader == own
    k_anchor = jnp.where(is_leader, jnp.maximum(gains["k_anchor"], gains["k_relative"]), gains["k_anchor"])
    a = a + jnp.where(
        (k_anchor > 0) | ~any_seen,
        kv * (e_abs_v + clip_norm((jnp.maximum(k_anchor, 1e-6) / kv) * e_abs, gains["max_speed_m_s"])),
        0.0,
    )
    # Integral action on the error the loops act on (anti-windup: zone and clip).
    e_int = jnp.where(any_seen, gains["k_relative"] * e_rel, 0.0) + jnp.where((k_anchor > 0) | ~any_seen, k_anchor * e_abs, 0.0)
    e_big = jnp.maximum(jnp.sqrt(jnp.sum(e_abs * e_abs)), jnp.where(any_seen, jnp.sqrt(jnp.sum(e_rel * e_rel)), 0.0))
    inside = ctx.active & (e_big < gains["integral_zone_m"])
    lam = gains["integral_rate_1_s"]
    lim = gains["max_integral_accel_m_s2"] / jnp.maximum(lam, 1e-12)
    integ = integ.at[:2].set(jnp.where(inside, jnp.clip(integ[:2] + gains["control_dt_s"] * e_int, -lim, lim), integ[:2]))
    a = a + ctx.ref_accel[:2] + lam * integ[:2]
    force = to_body(theta, gains["mass_kg"] * a)
    torque = attitude_torque(
        gains, theta, obs.velocity[2], ctx.ref_pose[2], ctx.ref_velocity[2], ctx.ref_accel[2],
        gains["heading_omega_rad_s"], 1.0, gains["max_yaw_rate_rad_s"],
    )
    w = cbf.filter_wrench(gains, obs, saturate_wrench(gains, force, torque))
    return jnp.where(ctx.active, w, 0.0), integ


rendezvous_init, rendezvous_step, rendezvous_act = estimator.stateful(_rendezvous)
formation_init, formation_step, formation_act = estimator.stateful(_formation)


CONSENSUS_RENDEZVOUS = Policy(
    name="consensus_rendezvous",
    output="wrench",
    summary="consensus rendezvous from relative sensing only (spring of rest length spacing_m to each neighbour)",
    gains={
        "k_position": Gain(0.08, "consensus gain on relative position, 1/s^2", lo=0.0, lo_open=True),
        "k_velocity": Gain(0.6, "consensus gain on relative velocity, 1/s", lo=0.0, lo_open=True),
        "spacing_m": Gain(0.5, "rest length of each neighbour spring, m (> 2 radii keeps the discs apart)", lo=0.0),
        "max_speed_m_s": Gain(0.12, "largest closing speed the position loop asks for, m/s", lo=0.0, lo_open=True),
        "k_yaw_rate": Gain(1.0, "yaw-rate damping (own gyro), 1/s", lo=0.0),
        **estimator.gains(),
        **cbf.gains(),
        **common_limits(),
    },
    act=rendezvous_act,
    init=rendezvous_init,
    step=rendezvous_step,
)

FORMATION_CONSENSUS = Policy(
    name="formation_consensus",
    output="wrench",
    summary="formation keeping: consensus on offset relative positions (or leader-follower), optional anchor to the slot",
    gains={
        "k_relative": Gain(0.15, "gain on the relative offset errors, 1/s^2", lo=0.0),
        "k_anchor": Gain(0.05, "gain on the own absolute slot error, 1/s^2 (0: pure consensus)", lo=0.0),
        "k_velocity": Gain(0.8, "velocity gain of both loops, 1/s", lo=0.0, lo_open=True),
        "leader_only": Gain(0.0, "1: followers use only the leader's slot (leader-follower); 0: all neighbours", lo=0.0, hi=1.0),
        "max_speed_m_s": Gain(0.15, "largest closing speed the position loops ask for, m/s", lo=0.0, lo_open=True),
        "heading_omega_rad_s": Gain(1.0, "heading natural frequency (critically damped), rad/s", lo=0.0, lo_open=True),
        "max_yaw_rate_rad_s": Gain(0.5, "largest yaw rate on the way, rad/s", lo=0.0, lo_open=True),
        "integral_rate_1_s": Gain(0.1, "integral gain over the position gains, 1/s (Routh: below k_velocity); 0: no integral action", lo=0.0),
        "integral_zone_m": Gain(0.3, "the integrator runs only while the slot errors are below this, m", lo=0.0),
        "max_integral_accel_m_s2": Gain(0.02, "largest acceleration of the integral term, m/s^2 (2 mrad of tilt)", lo=0.0),
        **estimator.gains(),
        **cbf.gains(),
        **common_limits(),
    },
    act=formation_act,
    init=formation_init,
    step=formation_step,
)
