"""What the allocation tests share: tolerances named once, and compiled programs.

Every distinct batch shape, dtype, scalar-or-array bound and presence of ``dual0``
is a separate compile of :func:`formation.allocation.solve` (6-7 s CPU each, its
Jacobian about 40 s: docs/performance.md, "The test suite"), so the tests route
their problems through a few programs:

* :func:`solve_padded`: a batch of problems on one ``(3, N)`` layout padded to
  ``BATCH`` rows (the shape of ``test_solver``'s fixture), array bounds, one
  program per dtype, and one more per dtype with ``dual0``. Rows are independent
  problems (the kernel is elementwise over the batch), so padding changes no row.
* :data:`value_and_jacobian`: one unbatched problem's full result and the
  Jacobian of its thrust with respect to the demand, from one program per dtype.
"""

import jax
import jax.numpy as jnp
import numpy as np

from formation.allocation import solve

#: float64: thrusts agree with piqp to this (N) where the demand is reachable.
F64_THRUST_ATOL = 1e-6
#: float64: both objectives (weighted residual^2, then x'x) match piqp to this
#: relative error, plus F64_OBJECTIVE_FLOOR absolute for residuals near 0.
F64_OBJECTIVE_RTOL = 1e-6
F64_OBJECTIVE_FLOOR = 1e-12

#: rows of every padded batch: test_solver's 10,000 random demands and 8 edge rows.
BATCH = 10_008


def _pad(x, dtype):
    x = jnp.asarray(x, dtype)
    extra = BATCH - x.shape[0]
    if extra < 0:
        raise ValueError(f"batch of {x.shape[0]} rows is larger than BATCH = {BATCH}")
    return jnp.pad(x, [(0, extra)] + [(0, 0)] * (x.ndim - 1), mode="edge")


def solve_padded(a, b, lb, ub, dtype, dual0=None):
    """``solve`` of ``m <= BATCH`` problems ``b (m, 3)``, ``lb, ub`` (broadcast to
    ``(m, N)``: always passed as arrays) on one layout ``a (3, N)``, cast to ``dtype`` and padded (last row repeated) to
    ``BATCH`` rows; the first ``m`` rows of the result, as numpy."""
    m, n = np.shape(b)[0], np.shape(a)[-1]
    pad = lambda v, width: _pad(np.broadcast_to(v, (m, width)), dtype)  # noqa: E731
    kwargs = {} if dual0 is None else {"dual0": pad(dual0, 3)}
    r = solve(jnp.asarray(a, dtype), pad(b, 3), pad(lb, n), pad(ub, n), **kwargs)
    return jax.tree_util.tree_map(lambda leaf: np.asarray(leaf)[:m], r)


def _thrust_and_result(a, b, lb, ub):
    r = solve(a, b, lb, ub)
    return r.thrust_n, r


#: ``value_and_jacobian(a (3, N), b (3,), lb (N,), ub (N,)) -> (jac (N, 3), result)``:
#: ``jax.jacobian`` (reverse mode) of the thrust with respect to the demand, with
#: the whole :class:`AllocationResult` of the same call. Bounds are traced here, so
#: ``lb > ub`` is flagged (``bounds_ok``), not raised.
value_and_jacobian = jax.jit(jax.jacobian(_thrust_and_result, argnums=1, has_aux=True))
