"""Station keeping and pose tracking on the double-integrator model.

Both controllers track the phase's reference ``ctx.ref_pose`` (with its rate and
acceleration as feedforward) from the agent's own noisy pose and velocity, and
command a body wrench that ``formation.world.step_wrench`` allocates to the
thrusters. The design model is the paper's double integrator per axis
(``x'' = f/m``, ``theta'' = tau/I``) with the nominal mass and inertia; the
closing speed and yaw rate are limited by a cascade (see
:func:`formation.controllers.base.tracking_accel`).

Both are stateful (``docs/policies.md``): they act on the Kalman-filtered
observation of :mod:`formation.controllers.estimator` (gain ``estimator``), and
an integrator on the position error rejects a steady disturbance (a table
tilt: ``g * 1 mrad = 9.8 mm/s^2``, which a PD with ``kp = 0.25 /s^2`` would
leave as a 4 cm offset): ``a += -kp * integral_rate_1_s * int(e dt)``, PID with
the integral gain ``ki = kp * lambda``, stable while ``lambda < kv`` (Routh on
``s^3 + kv s^2 + kp s + ki``). The integrator runs only while ``|e| <
integral_zone_m`` and its acceleration is clipped to ``max_integral_accel_m_s2``
(anti-windup).
"""

from __future__ import annotations

import jax.numpy as jnp

from formation.controllers.base import (
    Gain,
    Policy,
    attitude_torque,
    common_limits,
    saturate_wrench,
    to_body,
    to_inertial,
    tracking_accel,
)
from formation.controllers import cbf, estimator


def _shape_gains():
    return {
        "max_speed_m_s": Gain(0.15, "largest closing speed while far from the reference, m/s", lo=0.0, lo_open=True),
        "max_yaw_rate_rad_s": Gain(0.5, "largest yaw rate while far from the reference heading, rad/s", lo=0.0, lo_open=True),
        **integral_gains(0.2),
        **estimator.gains(),
        **cbf.gains(),
        **common_limits(),
    }


def integral_gains(zone_m):
    return {
        "integral_rate_1_s": Gain(0.1, "integral gain over the position gain (ki = kp x this), 1/s; 0: no integral action", lo=0.0),
        "integral_zone_m": Gain(zone_m, "the integrator runs only while the position error is below this, m", lo=0.0),
        "max_integral_accel_m_s2": Gain(0.02, "largest acceleration of the integral term, m/s^2 (2 mrad of tilt)", lo=0.0),
    }


def integrate(gains, integ, e, run):
    """Advance the integral of ``e`` (inertial, ``(2,)`` in a ``(3,)`` store) by one control step
    where ``run`` and ``|e|`` is inside the zone; the stored integral is clipped to the limit."""
    inside = run & (jnp.sqrt(jnp.sum(e * e)) < gains["integral_zone_m"])
    new = integ[:2] + gains["control_dt_s"] * e
    lim = gains["max_integral_accel_m_s2"] / jnp.maximum(gains["integral_scale"], 1e-12)
    new = jnp.clip(new, -lim, lim)
    return integ.at[:2].set(jnp.where(inside, new, integ[:2]))


def _track(gains, obs, ctx, kp, kv, kp_h, kv_h, integ):
    theta = obs.pose[2]
    v_inertial = to_inertial(theta, obs.velocity[:2])
    e = obs.pose[:2] - ctx.ref_pose[:2]
    e_dot = v_inertial - ctx.ref_velocity[:2]
    gains = {**gains, "integral_scale": kp * gains["integral_rate_1_s"]}
    integ = integrate(gains, integ, e, ctx.active)
    a = tracking_accel(e, e_dot, ctx.ref_accel[:2], kp, kv, gains["max_speed_m_s"]) - gains["integral_scale"] * integ[:2]
    force = to_body(theta, gains["mass_kg"] * a)
    # Heading: the same cascade, written with natural frequency and damping.
    omega_h = jnp.sqrt(kp_h)
    zeta_h = kv_h / (2.0 * omega_h)
    torque = attitude_torque(
        gains, theta, obs.velocity[2], ctx.ref_pose[2], ctx.ref_velocity[2], ctx.ref_accel[2], omega_h, zeta_h, gains["max_yaw_rate_rad_s"]
    )
    wrench = cbf.filter_wrench(gains, obs, saturate_wrench(gains, force, torque))
    return jnp.where(ctx.active, wrench, 0.0), integ


def _pd(gains, obs, ctx, integ, est):
    w, z = gains["omega_rad_s"], gains["zeta"]
    wh, zh = gains["heading_omega_rad_s"], gains["heading_zeta"]
    return _track(gains, obs, ctx, w * w, 2 * z * w, wh * wh, 2 * zh * wh, integ)


def lqr_gains(q_pos, q_vel, r):
    """Closed-form LQR of ``e'' = u`` with cost ``q_pos e^2 + q_vel e'^2 + r u^2``:
    ``u = -kp e - kv e'`` with ``kp = sqrt(q_pos / r)``, ``kv = sqrt(q_vel / r + 2 kp)``."""
    kp = jnp.sqrt(q_pos / r)
    return kp, jnp.sqrt(q_vel / r + 2.0 * kp)


def _lqr(gains, obs, ctx, integ, est):
    kp, kv = lqr_gains(gains["q_position"], gains["q_velocity"], gains["r_accel"])
    kph, kvh = lqr_gains(gains["q_heading"], gains["q_yaw_rate"], gains["r_yaw_accel"])
    return _track(gains, obs, ctx, kp, kv, kph, kvh, integ)


pd_init, pd_step, pd_act = estimator.stateful(_pd)
lqr_init, lqr_step, lqr_act = estimator.stateful(_lqr)


def idle_act(gains, obs, ctx):
    return jnp.zeros((3,), obs.pose.dtype)


POSE_PD = Policy(
    name="pose_pd",
    output="wrench",
    summary="PD pose tracking / station keeping of ctx.ref_pose from own pose (cascade speed limit)",
    gains={
        "omega_rad_s": Gain(0.5, "translational natural frequency, rad/s", lo=0.0, lo_open=True),
        "zeta": Gain(1.0, "translational damping ratio", lo=0.0, lo_open=True),
        "heading_omega_rad_s": Gain(1.0, "heading natural frequency, rad/s", lo=0.0, lo_open=True),
        "heading_zeta": Gain(1.0, "heading damping ratio", lo=0.0, lo_open=True),
        **_shape_gains(),
    },
    act=pd_act,
    init=pd_init,
    step=pd_step,
)

POSE_LQR = Policy(
    name="pose_lqr",
    output="wrench",
    summary="LQR (closed form, double integrator per axis) pose tracking of ctx.ref_pose",
    gains={
        "q_position": Gain(0.0625, "weight on position error, 1/m^2 (per unit accel weight)", lo=0.0, lo_open=True),
        "q_velocity": Gain(0.5, "weight on velocity error, s^2/m^2", lo=0.0),
        "r_accel": Gain(1.0, "weight on acceleration, s^4/m^2", lo=0.0, lo_open=True),
        "q_heading": Gain(1.0, "weight on heading error, 1/rad^2", lo=0.0, lo_open=True),
        "q_yaw_rate": Gain(0.5, "weight on yaw-rate error", lo=0.0),
        "r_yaw_accel": Gain(1.0, "weight on yaw acceleration", lo=0.0, lo_open=True),
        **_shape_gains(),
    },
    act=lqr_act,
    init=lqr_init,
    step=lqr_step,
)

IDLE = Policy(name="idle", output="wrench", summary="zero wrench (thrusters off)", gains={}, act=idle_act)

