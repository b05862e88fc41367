"""Reference allocation with qpsolvers + piqp (NumPy, one problem per call).

Promise: the same lexicographic problem as :func:`formation.allocation.solve`,
solved by a general-purpose interior-point QP solver, for testing and benchmarks:

0. the paper's problem ``argmin x'x`` s.t. ``A x = b``, ``lb <= x <= ub``; if piqp
   solves it with ``|A x - b| <= tolerance`` the demand is reachable and that is
   the answer. Otherwise:
1. phase 1: ``x1 = argmin |W^(1/2) (A x - b)|^2`` over ``lb <= x <= ub``;
2. ``c = A clip(x1, lb, ub)``, the closest reachable wrench (unique although ``x1``
   need not be);
3. phase 2: ``x = argmin x'x`` s.t. ``A x = c``, ``lb <= x <= ub``.

(Phase 1 first for every demand would be simpler but is less accurate: for a demand
on the boundary of the reachable set piqp's duality-gap tolerance turns into a
``sqrt(gap)`` wrench error.) Not jittable, not batched: one to three piqp calls per
problem.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from formation.allocation.defaults import default_weights

#: piqp's first-try tolerances on the KKT residuals (its defaults are 1e-8 / 1e-9)
#: and on the duality gap (defaults 1e-8 / 1e-9: too loose for a reference, since
#: an objective gap ``g`` leaves a ``sqrt(g)`` error in ``x``). If piqp gives up,
#: :func:`_qp` retries at looser settings.
PIQP_EPS = 1e-12
PIQP_GAP_EPS = 1e-15


@dataclasses.dataclass(frozen=True)
class ReferenceResult:
    """Attributes:
    thrust_n: ``(N,)`` thrusts, N.
    wrench: ``(3,)`` ``A @ thrust_n``.
    residual_norm: ``|W^(1/2) (b - wrench)|``.
    saturated: phase 1 found ``b`` out of reach.
    phase1_objective: ``|W^(1/2) (A x1 - b)|^2``.
    """

    thrust_n: np.ndarray
    wrench: np.ndarray
    residual_norm: float
    saturated: bool
    phase1_objective: float


def _qp(p, q, a_eq, b_eq, lb, ub, *, required=True):
    """piqp at the tight settings, retried at looser ones if it gives up."""
    # Imported here: qpsolvers pulls in SciPy (0.7 s), which the simulator itself
    # never needs, so importing formation (and a first env step) does not pay for it.
    import qpsolvers

    for eps, gap in ((PIQP_EPS, PIQP_GAP_EPS), (1e-11, 1e-12), (1e-10, 1e-10), (1e-8, 1e-9)):
        x = qpsolvers.solve_qp(
            p,
            q,
            A=a_eq,
            b=b_eq,
            lb=lb,
            ub=ub,
            solver="piqp",
            eps_abs=eps,
            eps_rel=eps,
            eps_duality_gap_abs=gap,
            eps_duality_gap_rel=gap,
        )
        if x is not None:
            return np.clip(x, lb, ub)
    if required:
        raise RuntimeError("piqp did not solve the allocation QP")
    return None


def solve_reference(a, b, lb, ub, *, weights=None, tolerance: float = 1e-9) -> ReferenceResult:
    """Solve one allocation problem with piqp (two phases, see the module docstring).

    Args:
        a: ``(3, N)`` wrench matrix.
        b: ``(3,)`` finite demand.
        lb, ub: ``(N,)`` bounds, N.
        weights: ``(3,)`` wrench-error weights; default
            :func:`formation.allocation.default_weights` of ``a``.
        tolerance: weighted residual ``|W^(1/2)(A x - b)|`` below which ``b`` counts
            as reachable.

    Returns:
        :class:`ReferenceResult`.
    """
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    n = a.shape[1]
    lb = np.broadcast_to(np.asarray(lb, np.float64), (n,)).copy()
    ub = np.maximum(np.broadcast_to(np.asarray(ub, np.float64), (n,)), lb)
    if weights is None:
        weights = np.asarray(default_weights(a))
    w = np.asarray(weights, np.float64)
    x = _qp(np.eye(n), np.zeros(n), a, b, lb, ub, required=False)
    if x is not None and np.sqrt(np.sum(w * (a @ x - b) ** 2)) <= tolerance:
        r = a @ x - b
        return ReferenceResult(x, a @ x, float(np.sqrt(r @ (w * r))), False, float(r @ (w * r)))
    aw = a.T * w  # (N, 3) = A' W
    x1 = _qp(aw @ a, -(aw @ b), None, None, lb, ub)
    r1 = a @ x1 - b
    f1 = float(r1 @ (w * r1))
    saturated = bool(np.sqrt(f1) > tolerance)
    x = _qp(np.eye(n), np.zeros(n), a, a @ x1, lb, ub)
    wrench = a @ x
    r = b - wrench
    return ReferenceResult(x, wrench, float(np.sqrt(r @ (w * r))), saturated, f1)
