"""Allocator numerics (issue 16): tiny demands, weight floor, bound checks, the
convergence certificate, derivatives and warm starts.

Shapes are kept few: batches of ``M`` problems on the paper's layout go through
``allocation_shared.solve_padded`` (one program per dtype, padded to the shape
``test_solver`` compiles anyway, and one with ``dual0``), single problems through
``allocation_shared.value_and_jacobian`` (result and Jacobian from one program per
dtype), so each dtype compiles ``solve`` a handful of times for the whole file.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from formation.allocation import MIN_TORQUE_ARM_M, default_weights, solve, solve_reference  # noqa: E402
from formation.params import paper_thrusters  # noqa: E402
from formation.thrusters import nominal_wrench_matrix  # noqa: E402

from allocation_shared import F64_OBJECTIVE_FLOOR, F64_OBJECTIVE_RTOL, F64_THRUST_ATOL, solve_padded, value_and_jacobian  # noqa: E402

M = 64
TMAX_N = 0.7
#: thrust at a tiny demand, divided by the demand's scale, against the same at a
#: 1e-3 scale: float32 rounding of a handful of steps.
HOMOGENEITY_RTOL = 1e-4
#: |A J - I| at zero demand (the wrench follows the demand), per dtype.
ZERO_JACOBIAN_ATOL = {jnp.float64: 1e-9, jnp.float32: 1e-5}
#: jacobian against central differences, float64, where the active set is fixed.
JACOBIAN_RTOL = 1e-5
JACOBIAN_STEP = 1e-6
#: float32: an answer this far (N) from piqp must say it did not converge.
F32_HARD_THRUST_ATOL = 1e-3
#: float32: at least this share of hard random layouts converges in the default budget.
F32_HARD_CONVERGED_SHARE = 0.9
#: warm start against cold, float32, default budget (N).
WARM_ATOL = 1e-4
#: float32 against float64 out of reach (N): the float32 rounding of the dual,
#: ``eps * rho * distance`` (docs/allocation.md, 2.5e-4 N worst on 10,000 demands).
F32_UNREACHABLE_THRUST_ATOL = 1e-3

SETTINGS = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def paper_a():
    return np.asarray(nominal_wrench_matrix(paper_thrusters(jnp.float64)))


def _layouts(rng, m, n):
    """Random layouts: nozzle angles uniform, positions within +-0.2 m."""
    ang = rng.uniform(0, 2 * np.pi, (m, n))
    pos = rng.uniform(-0.2, 0.2, (m, n, 2))
    return np.stack([-np.cos(ang), -np.sin(ang), pos[..., 1] * np.cos(ang) - pos[..., 0] * np.sin(ang)], axis=1)


def test_tiny_demands_give_proportional_thrust_in_float32(paper_a):
    a32 = jnp.asarray(paper_a, jnp.float32)
    direction = np.array([0.3, -0.2, 0.01])
    scales = np.logspace(-29.9, -12.1, M)
    b = jnp.asarray(scales[:, None] * direction, jnp.float32)
    r = solve_padded(a32, b, np.zeros(8), np.full(8, TMAX_N), jnp.float32)
    unit = np.asarray(solve(a32, jnp.asarray(1e-3 * direction, jnp.float32), 0.0, TMAX_N).thrust_n, np.float64) / 1e-3
    assert not np.any(r.saturated) and np.all(r.converged)
    per_unit = np.asarray(r.thrust_n, np.float64) / scales[:, None]
    assert np.max(np.abs(per_unit - unit)) <= HOMOGENEITY_RTOL * np.max(unit)
    # the example
    one = solve(a32, jnp.asarray(1e-30 * direction, jnp.float32), 0.0, TMAX_N)
    assert not bool(one.saturated) and float(jnp.max(one.thrust_n)) < 1e-29


def test_default_weights_have_a_floor():
    a = np.array([[1.0, -1.0, 0.0], [0.0, 0.0, 1.0], [1e-17, -1e-17, 1e-17]])
    assert float(default_weights(a)[2]) <= 1 / MIN_TORQUE_ARM_M**2 * (1 + 1e-12)
    a[2] = 0.0  # no torque at all: the weight cannot matter, 1 / (1 m)^2
    assert float(default_weights(a)[2]) == 1.0
    # the paper's layout: 1 / 0.14^2, untouched by the floor
    paper = np.asarray(nominal_wrench_matrix(paper_thrusters(jnp.float64)))
    assert float(default_weights(paper)[2]) == pytest.approx(1 / 0.14**2)


def test_lb_above_ub_is_rejected_or_flagged(paper_a):
    lb = np.zeros(8)
    ub = np.full(8, TMAX_N)
    lb[3] = 0.5
    ub[3] = 0.2
    with pytest.raises(ValueError, match=r"lb > ub at index \(3,\)"):
        solve(paper_a, np.array([0.1, 0.0, 0.0]), lb, ub)
    _, traced = value_and_jacobian(paper_a, np.array([0.1, 0.0, 0.0]), lb, ub)  # traced bounds
    assert not bool(traced.bounds_ok) and not bool(traced.converged)
    assert float(traced.thrust_n[3]) == 0.5  # sits at lb, as documented
    _, ok = value_and_jacobian(paper_a, np.array([0.1, 0.0, 0.0]), np.zeros(8), np.full(8, TMAX_N))
    assert bool(ok.bounds_ok) and bool(ok.converged)


def test_hard_layouts_converge_or_say_so():
    """200 random five-thruster layouts with reachable demands (issue 16)."""
    rng = np.random.default_rng(16)
    m, n = 200, 5
    a = _layouts(rng, m, n)
    lb, ub = np.zeros((m, n)), np.full((m, n), TMAX_N)
    b = np.einsum("mij,mj->mi", a, ub * rng.random((m, n)))
    ref = np.stack([solve_reference(a[i], b[i], lb[i], ub[i]).thrust_n for i in range(m)])
    r64 = solve(a, b, lb, ub)
    assert np.all(r64.converged) and np.max(np.abs(np.asarray(r64.thrust_n) - ref)) < F64_THRUST_ATOL
    cast = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    r32 = solve(cast(a), cast(b), cast(lb), cast(ub))
    err = np.max(np.abs(np.asarray(r32.thrust_n, np.float64) - ref), axis=1)
    conv = np.asarray(r32.converged)
    assert not np.any((err > F32_HARD_THRUST_ATOL) & conv), np.where((err > F32_HARD_THRUST_ATOL) & conv)
    assert np.mean(conv) >= F32_HARD_CONVERGED_SHARE


# value_and_jacobian (jax.jacobian of the thrust w.r.t. the demand, one problem,
# with the whole result) serves every single float64 problem of this file: one
# compile per dtype, most of this file's time.


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_jacobian_at_zero_demand_is_finite_and_wrench_follows(paper_a, dtype):
    a = jnp.asarray(paper_a, dtype)
    bound = jnp.zeros(8, dtype)
    jac, _ = value_and_jacobian(a, jnp.zeros(3, dtype), bound, bound + TMAX_N)
    assert np.all(np.isfinite(jac))
    assert np.max(np.abs(np.asarray(a @ jac) - np.eye(3))) < ZERO_JACOBIAN_ATOL[dtype]


def test_far_out_of_reach_on_three_thrusters_is_finite_in_float32(paper_a):
    """Regression: with only thrusters 1, 3 and 5 working, a pure f_y of 3.46 N
    (2.5 times their reach) gave NaN thrust in float32: on a ray that hardly moved
    two thrusters far outside their bounds (|q| ~ 1e-36) the kink (lo - z) / q
    overflowed to inf and the line search computed inf - inf."""
    b = np.array([5.09419496e-16, 3.45972586, 3.39728246e-17])
    ub = np.array([0, TMAX_N, 0, TMAX_N, 0, TMAX_N, 0, 0])
    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    _, r32 = value_and_jacobian(f32(paper_a), f32(b), f32(np.zeros(8)), f32(ub))
    _, r64 = value_and_jacobian(paper_a, b, np.zeros(8), ub)
    assert np.all(np.isfinite(np.asarray(r32.thrust_n))) and np.all(np.isfinite(np.asarray(r32.dual)))
    assert np.max(np.abs(np.asarray(r32.thrust_n, np.float64) - np.asarray(r64.thrust_n))) < F32_UNREACHABLE_THRUST_ATOL


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.05, 1.0))
def test_jacobian_matches_central_differences(seed, scale):
    """Random 8-thruster layouts and reachable demands, float64. (Out of reach the
    derivative of the unrolled iterations is looser, about 1e-3 relative:
    docs/allocation.md#derivatives.)"""
    rng = np.random.default_rng(seed)
    a = _layouts(rng, 1, 8)[0]
    lb = np.zeros(8)
    ub = np.full(8, TMAX_N)
    b = scale * (a @ (ub * rng.random(8)))
    jac = np.asarray(value_and_jacobian(a, b, lb, ub)[0])
    assert np.all(np.isfinite(jac))
    cols = []
    for e in np.eye(3):
        hi = np.asarray(value_and_jacobian(a, b + JACOBIAN_STEP * e, lb, ub)[1].thrust_n)
        lo = np.asarray(value_and_jacobian(a, b - JACOBIAN_STEP * e, lb, ub)[1].thrust_n)
        mid = np.asarray(value_and_jacobian(a, b, lb, ub)[1].thrust_n)
        on = lambda x: (x <= lb + 1e-9, x >= ub - 1e-9)  # noqa: E731
        if any(np.any(p != q) or np.any(p != s) for p, q, s in zip(on(hi), on(lo), on(mid))):
            return  # the active set changes within the step: no derivative to compare
        cols.append((hi - lo) / (2 * JACOBIAN_STEP))
    fd = np.stack(cols, axis=1)
    assert np.max(np.abs(jac - fd)) <= JACOBIAN_RTOL * max(1.0, np.max(np.abs(fd)))


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.05, 3.0))
def test_random_layouts_match_piqp_and_certify(seed, scale):
    """Property: float64 on a random layout with random faults agrees with piqp on
    both objectives and says it converged."""
    rng = np.random.default_rng(seed)
    a = _layouts(rng, 1, 8)[0]
    lb = np.where(rng.random(8) < 0.1, 0.3, 0.0)
    ub = np.where(rng.random(8) < 0.1, lb, TMAX_N)
    b = scale * (a @ (lb + (ub - lb) * rng.random(8)))
    _, r = value_and_jacobian(a, b, lb, ub)
    ref = solve_reference(a, b, lb, ub)
    w = np.asarray(default_weights(a))
    x, y = np.asarray(r.thrust_n), ref.thrust_n
    for f in (lambda v: np.sum(w * (a @ v - b) ** 2), lambda v: v @ v):
        assert abs(f(x) - f(y)) <= F64_OBJECTIVE_RTOL * f(y) + F64_OBJECTIVE_FLOOR
    assert bool(r.converged) and np.all(x >= lb) and np.all(x <= ub)


def test_warm_start_is_never_worse_than_cold(paper_a):
    """A controller-like sequence of demands (in and out of reach, some thrusters
    failed), warm-started from the previous step's dual, and a garbage ``dual0``."""
    rng = np.random.default_rng(5)
    a32 = jnp.asarray(paper_a, jnp.float32)
    steps = 10
    t = 0.1 * np.arange(steps)
    freq, phase = rng.uniform(0.05, 0.5, (M, 3)), rng.uniform(0, 2 * np.pi, (M, 3))
    amp = rng.uniform(0, 2.0, (M, 3)) * np.array([1, 1, 0.15])
    b = amp * np.sin(2 * np.pi * freq * t[:, None, None] + phase)  # (steps, M, 3)
    lb = np.zeros(8)
    ub = np.asarray(jnp.asarray(np.where(rng.random((M, 8)) < 0.1, 0.0, TMAX_N), jnp.float32))
    dual = None
    for k in range(steps):
        bk = np.asarray(jnp.asarray(b[k], jnp.float32))
        cold = solve_padded(a32, bk, lb, ub, jnp.float32)
        warm = solve_padded(a32, bk, lb, ub, jnp.float32, dual0=cold.dual if dual is None else dual)
        dual = warm.dual
        ref = np.stack([solve_reference(paper_a, b[k, i], 0.0, np.asarray(ub[i], np.float64)).thrust_n for i in range(0, M, 8)])
        e_cold = np.abs(np.asarray(cold.thrust_n, np.float64)[::8] - ref).max()
        e_warm = np.abs(np.asarray(warm.thrust_n, np.float64)[::8] - ref).max()
        assert e_warm <= e_cold + WARM_ATOL, (k, e_warm, e_cold)
    garbage = jnp.asarray(1e6 * rng.normal(size=(M, 3)), jnp.float32)
    bad = solve_padded(a32, bk, lb, ub, jnp.float32, dual0=garbage)
    assert np.max(np.abs(np.asarray(bad.thrust_n) - np.asarray(cold.thrust_n))) <= WARM_ATOL
