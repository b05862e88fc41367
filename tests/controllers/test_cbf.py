"""The CBF collision-avoidance filter (formation.controllers.cbf): exact no-op where
it should be, the half-plane condition where it acts, and two sliders flown head-on
(ideal double integrators, perfect relative sensing) with and without it."""

import jax

jax.config.update("jax_enable_x64", True)

import math

import controller_case as case
import jax.numpy as jnp
import numpy as np
import pytest
from controller_case import CONTROL_DT_S

from formation.controllers import POLICIES, cbf
from formation.controllers.cbf import DEFAULT_DISTANCE_M
from formation.params import PAPER_DIAMETER_M

MASS_KG, INERTIA_KG_M2 = 4.436, 1.092
SUBSTEPS = 50
#: Separation lost to the zero-order hold of the 0.5 s control step and to the
#: few Dykstra passes, m (the barrier holds at the control instants).
SEPARATION_TOL_M = 0.02
#: Distance of the filter's few Dykstra passes from the exact projection, m/s^2
#: (1 % of the 0.18 m/s^2 that 0.8 N gives).
PROJECTION_TOL = 2e-3


def test_filter_is_exact_no_op_when_far_apart_or_off():
    g = case.gains("pose_pd", cbf=1.0)
    wrench = jnp.asarray([0.6, -0.3, 0.1])
    # 2 m away, closing at 0.15 m/s: the condition holds with room to spare.
    obs = case.observation([1.0, 1.0, 0.3], [0.15, 0, 0], [[2.0, 0.0], [0.0, -1.5]], [[-0.15, 0.0], [0.0, 0.0]], index=[1, 2], mask=[True, True])
    np.testing.assert_array_equal(cbf.filter_wrench(g, obs, wrench), wrench)
    # Off: untouched even when about to collide.
    near = case.observation([1.0, 1.0, 0.0], [0.15, 0, 0], [[0.4, 0.0], [0, 0]], [[-0.15, 0.0], [0, 0]], index=[1, -1], mask=[True, False])
    off = case.gains("pose_pd")
    np.testing.assert_array_equal(cbf.filter_wrench(off, near, wrench), wrench)
    # A masked slot is ignored, however near.
    hidden = near.replace(neighbour_mask=jnp.asarray([False, False]))
    np.testing.assert_array_equal(cbf.filter_wrench(g, hidden, wrench), wrench)


def test_one_neighbour_is_the_closed_form_projection():
    g = case.gains("pose_pd", cbf=1.0, max_force_n=10.0)  # no clipping, to see the projection itself
    rho, nu = np.array([[0.5, 0.1]]), np.array([[-0.2, 0.0]])
    wrench = jnp.asarray([0.5, 0.0, 0.0])  # pushing toward the neighbour
    out = cbf.filter_wrench(g, case.observation([1.0, 1.0, 0.0], [0.2, 0, 0], rho, nu, index=[1], mask=[True]), wrench)
    n, c = cbf.constraints(g, jnp.asarray(rho), jnp.asarray(nu), jnp.asarray([True]))
    a = np.asarray(wrench[:2]) / MASS_KG
    n0, c0 = np.asarray(n[0]), float(c[0])
    assert n0 @ a < c0  # the command violates the condition
    expect = a + (c0 - n0 @ a) / (n0 @ n0) * n0
    np.testing.assert_allclose(np.asarray(out[:2]) / MASS_KG, expect, rtol=1e-12)
    assert out[2] == wrench[2]  # torque untouched


def _nearest_feasible(a, n, c):
    """Reference: the nearest point of the 2-D polygon {n_k . x >= c_k}, by enumeration
    (``a`` itself, its projection on each line, the vertex of each pair of lines)."""
    cands = [a] + [a + (ck - nk @ a) / (nk @ nk) * nk for nk, ck in zip(n, c)]
    for i in range(len(n)):
        for j in range(i + 1, len(n)):
            m = np.stack([n[i], n[j]])
            if abs(np.linalg.det(m)) > 1e-12:
                cands.append(np.linalg.solve(m, [c[i], c[j]]))
    ok = [x for x in cands if np.all(n @ x >= c - 1e-12)]
    return min(ok, key=lambda x: np.sum((x - a) ** 2))


def test_several_neighbours_is_the_nearest_safe_command():
    g = case.gains("formation_consensus", cbf=1.0, max_force_n=10.0)
    # Two neighbours ahead (one to the left), one behind far away, closing.
    rho = np.array([[0.6, 0.05], [0.45, 0.45], [-1.5, 0.0]])
    nu = np.array([[-0.12, 0.0], [-0.05, -0.08], [0.1, 0.0]])
    mask = jnp.asarray([True, True, True])
    wrench = jnp.asarray([0.8, 0.3, 0.0])
    out = cbf.filter_wrench(g, case.observation([1.0, 1.0, 0.0], [0, 0, 0], rho, nu, index=[1, 2, 3], mask=mask), wrench)
    n, c = (np.asarray(x) for x in cbf.constraints(g, jnp.asarray(rho), jnp.asarray(nu), mask))
    a = np.asarray(out[:2]) / MASS_KG
    a0 = np.asarray(wrench[:2]) / MASS_KG
    assert np.sum(n @ a0 < c) >= 1  # the command was unsafe
    assert np.all(n @ a >= c - PROJECTION_TOL)
    np.testing.assert_allclose(a, _nearest_feasible(a0, n, c), atol=PROJECTION_TOL)


def _fly_head_on(policy, seconds=60.0, lateral_m=0.0, **gains):
    """Two ideal double integrators swap places along y = 2 (0.5 s ZOH), each
    tracking the other's start with ``policy``; perfect relative sensing.
    Returns the smallest centre distance (m) and the final positions."""
    p = POLICIES[policy]
    g = case.gains(policy, **gains)
    step = jax.jit(lambda obs, ctx, s: p.step(g, obs, ctx, s))
    x = np.array([[1.0, 2.0, 0.0], [3.0, 2.0 + lateral_m, math.pi]])
    v = np.zeros((2, 3))
    goals = [(3.0, 2.0, 0.0), (1.0, 2.0, math.pi)]
    states = [p.init(g, 2, jnp.float64) for _ in range(2)]
    d_min = np.inf
    for _ in range(int(seconds / CONTROL_DT_S)):
        forces = []
        for i in range(2):
            j = 1 - i
            c, s = math.cos(x[i, 2]), math.sin(x[i, 2])
            to_body = np.array([[c, s], [-s, c]])
            vb = np.concatenate([to_body @ v[i, :2], v[i, 2:]])
            rho = np.zeros((2, 2))
            nu = np.zeros((2, 2))
            rho[j] = to_body @ (x[j, :2] - x[i, :2])
            nu[j] = to_body @ (v[j, :2] - v[i, :2])
            obs = case.observation(x[i], vb, rho, nu, index=[j if k == j else -1 for k in range(2)], mask=[k == j for k in range(2)])
            w, states[i] = step(obs, case.context(i, goals[i], n_agents=2), states[i])
            w = np.asarray(w)
            forces.append((np.array([[c, -s], [s, c]]) @ w[:2], w[2]))
        for _ in range(SUBSTEPS):
            for i in range(2):
                v[i, :2] += forces[i][0] / MASS_KG * (CONTROL_DT_S / SUBSTEPS)
                v[i, 2] += forces[i][1] / INERTIA_KG_M2 * (CONTROL_DT_S / SUBSTEPS)
            x += v * (CONTROL_DT_S / SUBSTEPS)
            d_min = min(d_min, float(np.linalg.norm(x[0, :2] - x[1, :2])))
    return d_min, x


@pytest.mark.parametrize("policy", ["pose_pd", "pose_lqr"])
def test_head_on_collides_without_and_keeps_the_distance_with(policy):
    d_off, _ = _fly_head_on(policy)
    assert d_off < PAPER_DIAMETER_M  # the discs would overlap (the ideal model flies through)
    d_on, _ = _fly_head_on(policy, cbf=1.0)
    assert d_on >= DEFAULT_DISTANCE_M - SEPARATION_TOL_M


def test_head_on_slightly_offset_passes_and_arrives():
    """With a 2 cm lateral offset the symmetry breaks: they slide round each other."""
    d_on, x = _fly_head_on("pose_pd", seconds=120.0, lateral_m=0.02, cbf=1.0)
    assert d_on >= DEFAULT_DISTANCE_M - SEPARATION_TOL_M
    np.testing.assert_allclose(x[0, :2], [3.0, 2.0], atol=0.05)


def test_safe_force_stays_within_the_force_limit():
    """The projection seeks the safe force among those the controller may ask (the disc)."""
    g = case.gains("consensus_rendezvous", cbf=1.0)
    rho = np.array([[0.5, 0.05], [0.45, 0.45]])
    nu = np.array([[-0.12, 0.0], [-0.05, -0.08]])
    wrench = jnp.asarray([0.8, 0.0, 0.0])
    out = cbf.filter_wrench(g, case.observation([1.0, 1.0, 0.0], [0, 0, 0], rho, nu, index=[1, 2], mask=jnp.asarray([True, True])), wrench)
    assert np.linalg.norm(out[:2]) <= float(g["max_force_n"]) * (1 + 1e-6)
    n, c = (np.asarray(x) for x in cbf.constraints(g, jnp.asarray(rho), jnp.asarray(nu), jnp.asarray([True, True])))
    assert np.all(n @ (np.asarray(out[:2]) / MASS_KG) >= c - PROJECTION_TOL)  # reachable here: both hold
