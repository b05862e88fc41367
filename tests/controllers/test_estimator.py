"""The controllers' state: the Kalman filter (noise reduction, coasting through
dropouts) and the integral action that rejects a table tilt."""

import jax

jax.config.update("jax_enable_x64", True)

import math

import controller_case as case
import jax.numpy as jnp
import numpy as np
from controller_case import A

from formation.controllers import POLICIES
from formation.controllers.estimator import init_state, update

G_M_S2 = 9.80665
TILT_RAD = 1.0e-3  # the stress suite's largest tilt
DT_S = 0.5
#: coasting error after coast_s, as a fraction of the error of holding the last sighting.
COAST_BETTER_THAN_HOLD = 0.75  # seed 0: measured 0.53
COAST_PSD = 2.0e-5
#: residual position error allowed with integral action after 120 s (m).
INTEGRAL_TOL_M = 0.005
#: the PD alone leaves a / kp; allowed relative mismatch of that reference.
PD_OFFSET_RTOL = 0.1


def _fly_tilted(name, seconds=120.0, **gains):
    """Ideal planar rigid body holding (2, 2) under a constant push g * tilt along x,
    the controller's state carried step to step (as the rollout does)."""
    p = POLICIES[name]
    g = case.gains(name, **gains)
    step = jax.jit(lambda obs, ctx, s: p.step(g, obs, ctx, s))
    s = p.init(g, A, jnp.float64)
    m = 4.436
    x = np.array([2.0, 2.0, 0.0])
    v = np.zeros(3)
    for _ in range(int(seconds / DT_S)):
        w, s = step(case.observation(x, v), case.context(), s)
        w = np.asarray(w)
        for _ in range(50):
            v[:2] += (w[:2] / m + [G_M_S2 * TILT_RAD, 0.0]) * 0.01
            v[2] += w[2] / 1.092 * 0.01
            x += v * 0.01
    return x


def test_integral_action_rejects_a_tilt():
    x = _fly_tilted("pose_pd")
    assert abs(x[0] - 2.0) < INTEGRAL_TOL_M and abs(x[1] - 2.0) < INTEGRAL_TOL_M
    # Without it the PD (omega 0.5 rad/s: kp = 0.25 /s^2) on the raw pose sags by
    # a / kp = 39 mm (on the filtered pose by more: the filter's model does not
    # know the push, which the integral's command then cancels).
    x0 = _fly_tilted("pose_pd", integral_rate_1_s=0.0, estimator=0.0)
    np.testing.assert_allclose(x0[0] - 2.0, G_M_S2 * TILT_RAD / 0.25, rtol=PD_OFFSET_RTOL)


_update = jax.jit(lambda g, obs, ctx, s: update(g, obs, ctx, s, DT_S))


def test_filter_smooths_and_coasts_a_neighbour_through_dropouts():
    """Neighbour 1 moves at a constant 2 cm/s; seen with 2 cm noise for 40 steps,
    then not at all: the filter beats the raw noise, and coasts it on its velocity
    until coast_s, when it leaves the mask. With a model noise below the default
    (a neighbour that does not manoeuvre) the coasting beats a stale hold."""
    g = case.gains("pose_pd", est_accel_psd=COAST_PSD)
    rng = np.random.default_rng(0)
    s = init_state(A, jnp.float64)
    vel = np.array([0.02, 0.0])
    errs_f, errs_raw = [], []
    coast_steps = int(float(g["coast_s"]) / DT_S)
    for k in range(40 + coast_steps + 1):
        truth = np.array([0.5, 0.2]) + vel * k * DT_S
        seen = k < 40
        rho = truth + 0.02 * rng.standard_normal(2)
        obs = case.observation([2.0, 2.0, 0.0], rho=[rho, [0.0, 0.0]], nu=[vel + 0.02 * rng.standard_normal(2), [0.0, 0.0]],
                   index=[1, -1], mask=[seen, False])
        f, s = _update(g, obs, case.context(), s)
        if 20 <= k < 40:
            errs_f.append(np.linalg.norm(np.asarray(f.neighbour_position_m[1]) - truth))
            errs_raw.append(np.linalg.norm(rho - truth))
        if k == 40 + coast_steps - 1:
            assert bool(f.neighbour_mask[1])
            # Coasting on the filtered velocity beats holding the last sighting
            # (which is off by vel * coast_s = 10 cm by then).
            coast_err = np.linalg.norm(np.asarray(f.neighbour_position_m[1]) - truth)
            assert coast_err < COAST_BETTER_THAN_HOLD * np.linalg.norm(vel) * float(g["coast_s"])
    assert not bool(f.neighbour_mask[1]) and int(f.neighbour_index[1]) == -1
    assert not bool(f.neighbour_mask[0])  # self is never a neighbour
    assert np.sqrt(np.mean(np.square(errs_f))) < 0.5 * np.sqrt(np.mean(np.square(errs_raw)))


def test_docking_heading_tracks_a_spinning_target_without_lag():
    """The chaser already on the target's axis, target spinning at 3 deg/s: the
    heading loop damps the rate relative to the target (no torque when the chaser
    turns with it), where the absolute-rate loop fights the turn."""
    rate = math.radians(3.0)
    p = POLICIES["docking_approach"]
    for ff, expect_zero in ((1.0, True), (0.0, False)):
        g = case.gains("docking_approach", feedforward_rate=ff)
        step = jax.jit(lambda obs, ctx, s, g=g: p.step(g, obs, ctx, s))
        s = p.init(g, A, jnp.float64)
        # The relative heading stays 0 while both turn at `rate`: the filter learns
        # a relative rate of 0, and the target's rate is the own gyro's.
        for _ in range(10):
            obs = case.observation([1.0, 2.0, 0.0], vel=[0.0, 0.0, rate], rho=[[0.6, 0.0], [0.0, 0.0]], dpsi=[0.0, 0.0],
                       index=[1, -1], mask=[True, False])
            w, s = step(obs, case.context(partner=1, port=0.0, pport=math.pi), s)
        torque = float(w[2])
        if expect_zero:
            assert abs(torque) < 1e-3
        else:
            assert torque < -1e-3  # damps the absolute rate: brakes the turn
