"""Controllers: registry, jit/vmap, what each one promises on simple cases."""

import jax

jax.config.update("jax_enable_x64", True)

import math

import controller_case as case
import jax.numpy as jnp
import numpy as np
import pytest

from formation.controllers import POLICIES, rc_schedule
from formation.thrusters import DIRECTED_MOTIONS, MOTION_NAMES


def test_registry_and_outputs_under_jit_and_vmap():
    assert set(POLICIES) >= {"idle", "pose_pd", "pose_lqr", "consensus_rendezvous", "formation_consensus", "docking_approach", "rc_script", "ramp_wrench"}
    obs = jax.tree.map(lambda x: jnp.stack([x] * 4), case.observation([1.0, 1.0, 0.3]))
    ctx = jax.tree.map(lambda x: jnp.stack([x] * 4), case.context())
    for name, p in POLICIES.items():
        if name in ("trained", "trained_motion"):
            # A trained actor accepts only the observation size it was trained
            # on; tests/env/test_trained_policy.py flies it on its scenario.
            continue
        out = jax.jit(jax.vmap(p.act, in_axes=(None, 0, 0)))(case.gains(name), obs, ctx)
        if p.output == "wrench":
            assert out.shape == (4, 3), name
            assert np.all(np.isfinite(out)), name
        else:
            assert out.shape == (4,) and jnp.issubdtype(out.dtype, jnp.integer), name


def _fly_double_integrator(name, pose0, seconds=60.0, **gains):
    """Ideal planar rigid body (no thrusters) under a pose tracker, 0.5 s ZOH."""
    p = POLICIES[name]
    g = case.gains(name, **gains)
    act = jax.jit(lambda obs, ctx: p.act(g, obs, ctx))
    m, inertia = 4.436, 1.092
    x = np.array(pose0, float)
    v = np.zeros(3)  # inertial vx, vy, r
    for _ in range(int(seconds / 0.5)):
        c, s = math.cos(x[2]), math.sin(x[2])
        vb = [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
        w = np.asarray(act(case.observation(x, vb), case.context()))
        f = np.array([c * w[0] - s * w[1], s * w[0] + c * w[1]])
        for _ in range(50):
            v[:2] += f / m * 0.01
            v[2] += w[2] / inertia * 0.01
            x += v * 0.01
    return x, v


@pytest.mark.parametrize("name", ["pose_pd", "pose_lqr"])
def test_pose_trackers_converge(name):
    x, v = _fly_double_integrator(name, [1.0, 1.3, 1.0])
    np.testing.assert_allclose(x[:2], [2.0, 2.0], atol=0.02)
    assert abs(x[2]) < 0.02 and np.linalg.norm(v) < 0.01


def test_lqr_gains_closed_form():
    from formation.controllers.station import lqr_gains

    kp, kv = lqr_gains(4.0, 0.0, 1.0)
    # CARE of the double integrator with Q = diag(4, 0), R = 1: K = [2, 2].
    assert float(kp) == pytest.approx(2.0) and float(kv) == pytest.approx(2.0)


def test_rendezvous_uses_relative_sensing_only():
    g = case.gains("consensus_rendezvous")
    kw = dict(rho=[[1.0, 0.2], [0.3, -1.0]], nu=[[0.01, 0.0], [0.0, 0.02]], index=[1, 2], mask=[True, True])
    w1 = case.act("consensus_rendezvous", g, case.observation([1.0, 1.0, 0.2], **kw), case.context())
    w2 = case.act("consensus_rendezvous", g, case.observation([3.0, 0.5, 0.2], **kw), case.context(ref=(0.0, 0.0, 1.0)))  # own position, reference: ignored
    np.testing.assert_allclose(w1[:2], w2[:2])
    assert w1[0] > 0  # pulled toward the neighbours
    none = case.act("consensus_rendezvous", g, case.observation([1.0, 1.0, 0.2]), case.context())
    np.testing.assert_allclose(none[:2], 0.0)


def test_docking_approach_closes_along_the_axis():
    p = POLICIES["docking_approach"]
    g = case.gains("docking_approach")
    # Target 1.5 m straight ahead, same heading, its port at 180 deg faces us.
    obs = case.observation([1.0, 2.0, 0.0], rho=[[1.5, 0.0], [0, 0]], index=[1, -1], mask=[True, False])
    w = p.act(g, obs, case.context(partner=1, port=0.0, pport=math.pi))
    assert w[0] > 0 and abs(w[1]) < 1e-6 and abs(w[2]) < 1e-6
    # Closing at the contact speed, 5 mm from contact: nothing more to ask.
    obs = case.observation([1.0, 2.0, 0.0], rho=[[0.355, 0.0], [0, 0]], nu=[[-0.02, 0.0], [0, 0]], index=[1, -1], mask=[True, False])
    w = p.act(g, obs, case.context(partner=1, port=0.0, pport=math.pi))
    assert abs(w[0]) < 0.01
    # Partner not seen: silent.
    w = p.act(g, case.observation([1.0, 2.0, 0.0]), case.context(partner=1, port=0.0, pport=math.pi))
    np.testing.assert_allclose(w, 0.0)


def test_rc_schedule_valve_fraction():
    seq = MOTION_NAMES
    sched = rc_schedule(seq, 0.30, 1, 2000, 0.5)
    valves = np.array([len(DIRECTED_MOTIONS[MOTION_NAMES[m]]) if m < 6 else 0 for m in sched])
    assert valves.mean() == pytest.approx(0.30, rel=0.01)
    fired = [m for m in sched if m < 6]
    assert fired[:6] == list(range(6))  # the motions in turn


def test_ramp_is_piecewise_linear_on_all_channels():
    p = POLICIES["ramp_wrench"]
    g = case.gains("ramp_wrench", knots_s=(0.0, 2.0, 4.0), values=(0.0, 1.0, -1.0), scale=(0.1, 0.2, 0.3))
    w = p.act(g, case.observation([1, 1, 0]), case.context(t=1.0))
    np.testing.assert_allclose(w, [0.05, 0.1, 0.15])
    w = p.act(g, case.observation([1, 1, 0]), case.context(t=5.0))
    np.testing.assert_allclose(w, 0.0)
