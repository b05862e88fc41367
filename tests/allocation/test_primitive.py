"""The traced solver as one primitive (``formation.allocation.primitive``), the
path the sweep's rollout takes: the same shapes and answers as the inline path
under ``jit(vmap(vmap(...)))``, derivatives, shape errors. Slow tier (compiles)."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from formation.allocation import allocate, solve  # noqa: E402
from formation.allocation.primitive import batched_trace, in_batched_trace  # noqa: E402
from formation.params import paper_thrusters  # noqa: E402
from formation.thrusters import nominal_wrench_matrix  # noqa: E402

pytestmark = pytest.mark.slow

#: float64, reachable demands: the two compiles of the same solver agree to this (N).
#: They differ only in how XLA compiles the batch (the primitive's program is the
#: solver at the whole batch's shape), so by float64 rounding amplified by the
#: fixed Newton budget; 1e-9 N is a billionth of a thruster's 0.6 N.
F64_SAME_SOLVER_ATOL_N = 1e-9


def _problems(runs=6, agents=2):
    r = np.random.default_rng(3)
    th = paper_thrusters(dtype=jnp.float64)
    thb = jax.tree.map(lambda v: jnp.broadcast_to(v, (runs, agents) + jnp.shape(v)), th)
    thb = thb.replace(stuck_closed=jnp.asarray(r.random((runs, agents, 8)) < 0.1))
    wrench = jnp.asarray(r.normal(size=(runs, agents, 3)) * [0.3, 0.3, 0.03])
    return thb, wrench


def test_nested_vmap_matches_inline_path():
    thb, wrench = _problems()
    f = jax.vmap(jax.vmap(allocate))
    inline = jax.jit(f)(thb, wrench)

    def opted(t, w):
        with batched_trace():
            assert in_batched_trace()
            return f(t, w)

    assert not in_batched_trace()
    jaxpr = jax.make_jaxpr(opted)(thb, wrench)
    assert "formation_allocation_solve" in str(jaxpr)
    prim = jax.jit(opted)(thb, wrench)
    for name in inline.__dataclass_fields__:
        a, b = getattr(inline, name), getattr(prim, name)
        assert a.shape == b.shape and a.dtype == b.dtype, name
    np.testing.assert_allclose(prim.thrust_n, inline.thrust_n, rtol=0, atol=F64_SAME_SOLVER_ATOL_N)
    np.testing.assert_array_equal(prim.saturated, inline.saturated)
    np.testing.assert_array_equal(prim.converged, inline.converged)


def test_derivative_and_scalar_bounds_and_errors():
    a = nominal_wrench_matrix(paper_thrusters(dtype=jnp.float64))
    b = jnp.asarray([0.2, -0.1, 0.01])

    def thrust_sum(b, opt):
        if opt:
            with batched_trace():
                return jnp.sum(solve(a, b, 0.0, 0.6).thrust_n)
        return jnp.sum(solve(a, b, 0.0, 0.6).thrust_n)

    g_prim = jax.jit(jax.grad(lambda b: thrust_sum(b, True)))(b)
    g_inline = jax.jit(jax.grad(lambda b: thrust_sum(b, False)))(b)
    np.testing.assert_allclose(g_prim, g_inline, rtol=1e-9, atol=1e-12)
    # vmap over per-problem scalar bounds and a batched demand
    ub = jnp.asarray([0.3, 0.6, 0.45])
    bs = jnp.stack([b, -b, 2 * b])
    with batched_trace():
        prim = jax.jit(jax.vmap(lambda w, u: solve(a, w, 0.0, u)))(bs, ub)
    inline = jax.jit(jax.vmap(lambda w, u: solve(a, w, 0.0, u)))(bs, ub)
    np.testing.assert_allclose(prim.thrust_n, inline.thrust_n, rtol=0, atol=F64_SAME_SOLVER_ATOL_N)
    with batched_trace(), pytest.raises(ValueError, match=r"b must have shape"):
        jax.jit(lambda w: solve(a, w, 0.0, 0.6))(jnp.zeros(4))
