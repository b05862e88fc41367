"""Batched JAX thrust allocation against qpsolvers + piqp, in both precisions.

One seeded set of ``COUNT`` demands (half reachable, half not, random fault masks;
:mod:`formation.allocation.problems`) plus edge-case rows (zero, huge, NaN, inf) is
solved once per dtype (two compiles); every test reads those results.
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

from formation.allocation import (  # noqa: E402
    PAPER_FAST_F64,
    allocate,
    default_weights,
    solve,
    solve_reference,
    thrust_bounds,
)
from formation.allocation.problems import random_problems  # noqa: E402
from formation.params import paper_thrusters  # noqa: E402
from formation.thrusters import nominal_wrench_matrix  # noqa: E402

from allocation_shared import BATCH, F64_OBJECTIVE_FLOOR, F64_OBJECTIVE_RTOL, F64_THRUST_ATOL  # noqa: E402

COUNT = 10_000
SEED = 20240611
#: float64: reachable demands are met to this (N, N m); thrusts agree with piqp to
#: F64_THRUST_ATOL (allocation_shared).
F64_WRENCH_ATOL = 1e-6
#: float64, unreachable: both objectives match piqp to F64_OBJECTIVE_RTOL relative
#: plus F64_OBJECTIVE_FLOOR absolute (allocation_shared: test_numerics uses them too).
#: float32 (rounding ~6e-8 relative; the unreachable dual grows to ~rho * distance,
#: see docs/allocation.md): looser, named separately.
F32_WRENCH_ATOL = 1e-5
F32_THRUST_ATOL = 1e-4
F32_UNREACHABLE_WRENCH_ATOL = 2e-3
F32_OBJECTIVE_RTOL = 5e-3
F32_OBJECTIVE_FLOOR = 1e-5
#: a thrust must be exactly inside its bounds (the solver returns a clip).
BOUND_SLACK = 0.0

EDGE_B = np.array(
    [
        [0.0, 0.0, 0.0],
        [1e6, -1e6, 1e5],
        [1e30, 1e30, -1e30],
        [-1e12, 0.0, 0.0],
        [np.nan, 0.0, 0.0],
        [np.inf, 1.0, 0.0],
        [-np.inf, -np.inf, np.inf],
        [0.1, np.nan, np.inf],
    ]
)
EDGE_FINITE = np.all(np.isfinite(EDGE_B), axis=1)
# test_numerics pads its batches to this fixture's shape, so they share its compile.
assert COUNT + len(EDGE_B) == BATCH


@pytest.fixture(scope="session")
def layout():
    thrusters = paper_thrusters(jnp.float64)
    a = np.asarray(nominal_wrench_matrix(thrusters))
    return thrusters, a, np.asarray(default_weights(a))


@pytest.fixture(scope="session")
def problems(layout):
    _, a, w = layout
    p = random_problems(a, 0.7, w, COUNT, seed=SEED)
    rng = np.random.default_rng(SEED + 1)
    edge_lb = np.zeros((len(EDGE_B), a.shape[1]))
    edge_ub = np.full_like(edge_lb, 0.7)
    edge_ub[1::2, rng.integers(0, a.shape[1])] = 0.0  # some edge rows with a failed thruster
    b = np.concatenate([p.b, EDGE_B])
    lb = np.concatenate([p.lb, edge_lb])
    ub = np.concatenate([p.ub, edge_ub])
    return p, b, lb, ub


@pytest.fixture(scope="session")
def reference(layout, problems):
    """piqp on every random problem (about 2-3 s on two cores)."""
    _, a, w = layout
    p = problems[0]
    refs = [solve_reference(a, p.b[i], p.lb[i], p.ub[i], weights=w) for i in range(COUNT)]
    x = np.stack([r.thrust_n for r in refs])
    f1 = np.array([r.phase1_objective for r in refs])
    return x, f1


def _solve(layout, problems, dtype):
    _, a, _ = layout
    _, b, lb, ub = problems
    cast = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    r = solve(cast(a), cast(b), cast(lb), cast(ub))
    return jax.tree_util.tree_map(np.asarray, r)


@pytest.fixture(scope="session")
def result64(layout, problems):
    return _solve(layout, problems, jnp.float64)


@pytest.fixture(scope="session")
def result32(layout, problems):
    return _solve(layout, problems, jnp.float32)


def _objectives(a, w, b, x):
    r = x @ a.T - b
    return np.sum(w * r * r, axis=1), np.sum(x * x, axis=1)


@pytest.mark.parametrize("which", ["result64", "result32"])
def test_bounds_hold_and_nothing_is_nan(which, problems, request):
    res = request.getfixturevalue(which)
    _, _, lb, ub = problems
    x = res.thrust_n.astype(np.float64)
    for leaf in jax.tree_util.tree_leaves(res):
        assert np.all(np.isfinite(leaf))
    lb_d, ub_d = lb.astype(res.thrust_n.dtype), ub.astype(res.thrust_n.dtype)
    assert np.all(x >= lb_d - BOUND_SLACK) and np.all(x <= ub_d + BOUND_SLACK)


def test_float64_reachable_is_exact_and_matches_piqp(layout, problems, reference, result64):
    _, a, _ = layout
    p = problems[0]
    x = result64.thrust_n[:COUNT]
    reach = p.reachable
    assert np.max(np.abs(x[reach] @ a.T - p.b[reach])) < F64_WRENCH_ATOL
    assert np.max(np.abs(x[reach] - reference[0][reach])) < F64_THRUST_ATOL
    assert not np.any(result64.saturated[:COUNT][reach])


def test_float64_unreachable_objectives_match_piqp(layout, problems, reference, result64):
    _, a, w = layout
    p = problems[0]
    out = ~p.reachable
    x = result64.thrust_n[:COUNT][out]
    f1, f2 = _objectives(a, w, p.b[out], x)
    r1, r2 = _objectives(a, w, p.b[out], reference[0][out])
    assert np.all(np.abs(f1 - r1) <= F64_OBJECTIVE_RTOL * r1 + F64_OBJECTIVE_FLOOR)
    assert np.all(np.abs(f2 - r2) <= F64_OBJECTIVE_RTOL * r2 + F64_OBJECTIVE_FLOOR)
    # the generator knows the closest reachable wrench exactly
    assert np.max(np.abs(x @ a.T - p.closest_wrench[out])) < F64_WRENCH_ATOL
    assert np.all(result64.saturated[:COUNT][out])


def test_float32_within_its_tolerances(layout, problems, reference, result32):
    _, a, w = layout
    p = problems[0]
    x = result32.thrust_n[:COUNT].astype(np.float64)
    reach, out = p.reachable, ~p.reachable
    assert np.max(np.abs(x[reach] @ a.T - p.b[reach])) < F32_WRENCH_ATOL
    assert np.max(np.abs(x[reach] - reference[0][reach])) < F32_THRUST_ATOL
    assert np.max(np.abs(x[out] @ a.T - p.closest_wrench[out])) < F32_UNREACHABLE_WRENCH_ATOL
    f1, f2 = _objectives(a, w, p.b[out], x[out])
    r1, r2 = _objectives(a, w, p.b[out], reference[0][out])
    assert np.all(np.abs(f1 - r1) <= F32_OBJECTIVE_RTOL * r1 + F32_OBJECTIVE_FLOOR)
    assert np.all(np.abs(f2 - r2) <= F32_OBJECTIVE_RTOL * r2 + F32_OBJECTIVE_FLOOR)
    assert not np.any(result32.saturated[:COUNT][reach])
    assert np.all(result32.saturated[:COUNT][out])


def test_paper_fast_schedule_float64(layout, problems, reference):
    """The shorter PAPER_FAST_F64 budget meets the float64 tolerances on the paper's layout."""
    _, a, w = layout
    p, b, lb, ub = problems
    r = solve(a, b[:COUNT], lb[:COUNT], ub[:COUNT], **PAPER_FAST_F64)
    x = np.asarray(r.thrust_n)
    reach, out = p.reachable, ~p.reachable
    assert np.all(x >= lb[:COUNT]) and np.all(x <= ub[:COUNT])
    assert np.max(np.abs(x[reach] @ a.T - p.b[reach])) < F64_WRENCH_ATOL
    assert np.max(np.abs(x[reach] - reference[0][reach])) < F64_THRUST_ATOL
    assert np.max(np.abs(x[out] @ a.T - p.closest_wrench[out])) < F64_WRENCH_ATOL
    f1, f2 = _objectives(a, w, p.b[out], x[out])
    r1, r2 = _objectives(a, w, p.b[out], reference[0][out])
    assert np.all(np.abs(f1 - r1) <= F64_OBJECTIVE_RTOL * r1 + F64_OBJECTIVE_FLOOR)
    assert np.all(np.abs(f2 - r2) <= F64_OBJECTIVE_RTOL * r2 + F64_OBJECTIVE_FLOOR)


def test_dual_reproduces_thrust(layout, problems, result64):
    _, a, _ = layout
    _, _, lb, ub = problems
    x = np.clip(result64.dual[:COUNT] @ a, lb[:COUNT], ub[:COUNT])
    assert np.max(np.abs(x - result64.thrust_n[:COUNT])) < F64_THRUST_ATOL


@pytest.mark.parametrize("which", ["result64", "result32"])
def test_edge_demands(which, problems, request, layout):
    res = request.getfixturevalue(which)
    _, a, w = layout
    _, b, lb, ub = problems
    edge = slice(COUNT, None)
    x = res.thrust_n[edge].astype(np.float64)
    assert np.array_equal(res.finite_demand[edge], EDGE_FINITE)
    # non-finite demand: the least-norm thrust in the box (here: all off), flagged
    assert np.all(x[~EDGE_FINITE] == np.clip(0.0, lb[edge], ub[edge])[~EDGE_FINITE])
    assert np.all(res.saturated[edge][~EDGE_FINITE])
    # zero demand with healthy thrusters: all off, not saturated
    assert np.all(x[0] == 0) and not res.saturated[COUNT]
    # huge demands saturate, pushing as far as possible towards the demand
    huge = np.arange(len(EDGE_B))[EDGE_FINITE][1:]
    assert np.all(res.saturated[edge][huge])
    wrench = x[huge] @ a.T
    assert np.all(np.sum(w * wrench * EDGE_B[huge], axis=1) > 0)


def test_allocate_uses_fault_bounds(layout, problems, result64):
    thrusters, a, _ = layout
    p, b, lb, ub = problems
    closed = jnp.asarray(ub == 0) & jnp.asarray(lb == 0)
    opened = jnp.asarray(lb > 0)
    faulty = thrusters.replace(stuck_closed=closed, stuck_open=opened)
    lb2, ub2 = thrust_bounds(faulty)
    assert np.array_equal(np.asarray(lb2), lb) and np.array_equal(np.asarray(ub2), ub)
    r = allocate(faulty, jnp.asarray(b))
    assert np.array_equal(np.asarray(r.thrust_n), result64.thrust_n)


def test_other_thruster_counts_and_batched_matrices():
    """Random layouts of 5 and 12 thrusters (one matrix per problem) against piqp."""
    rng = np.random.default_rng(SEED + 2)
    for n in (5, 12):
        m = 200
        ang = rng.uniform(0, 2 * np.pi, (m, n))
        pos = rng.uniform(-0.2, 0.2, (m, n, 2))
        a = np.stack([-np.cos(ang), -np.sin(ang), pos[..., 1] * np.cos(ang) - pos[..., 0] * np.sin(ang)], axis=1)
        lb = np.where(rng.random((m, n)) < 0.1, 0.3, 0.0)
        ub = np.where(rng.random((m, n)) < 0.1, lb, rng.uniform(0.3, 1.0, (m, n)))
        ub = np.maximum(ub, lb)
        b = np.einsum("mij,mj->mi", a, lb + (ub - lb) * rng.random((m, n)))
        b[m // 2 :] *= rng.uniform(1.5, 4.0, (m - m // 2, 1))  # mostly out of reach
        r = jax.tree_util.tree_map(np.asarray, solve(a, b, lb, ub))
        assert np.all(r.thrust_n >= lb) and np.all(r.thrust_n <= ub)
        w = np.asarray(default_weights(a))
        for i in range(m):
            ref = solve_reference(a[i], b[i], lb[i], ub[i], weights=w[i])
            f1, f2 = _objectives(a[i], w[i], b[i][None], r.thrust_n[i][None])
            g1, g2 = _objectives(a[i], w[i], b[i][None], ref.thrust_n[None])
            assert abs(f1[0] - g1[0]) <= F64_OBJECTIVE_RTOL * g1[0] + F64_OBJECTIVE_FLOOR, (n, i)
            assert abs(f2[0] - g2[0]) <= F64_OBJECTIVE_RTOL * g2[0] + F64_OBJECTIVE_FLOOR, (n, i)
            if not ref.saturated:
                assert np.max(np.abs(r.thrust_n[i] - ref.thrust_n)) < F64_THRUST_ATOL, (n, i)


def test_warm_start_and_single_problem(layout, problems, result64):
    """An unbatched call, warm-started from its own dual, returns the same answer."""
    _, a, _ = layout
    _, b, lb, ub = problems
    i = COUNT - 1  # unreachable
    r = solve(a, b[i], lb[i], ub[i], dual0=result64.dual[i])
    assert r.thrust_n.shape == (a.shape[1],)
    assert np.max(np.abs(np.asarray(r.thrust_n) - result64.thrust_n[i])) < F64_THRUST_ATOL
