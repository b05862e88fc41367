"""The result of :func:`formation.allocation.solve`.

Promises: :class:`AllocationResult` is a pytree whose leaves are all arrays
(the batch as leading axes), each documented with its units and meaning.
"""

from __future__ import annotations

from jaxtyping import Array, Bool, Float, Int

from formation.pytree import pytree_dataclass


@pytree_dataclass
class AllocationResult:
    """Outcome of one allocation (leaves carry the batch as leading axes).

    Attributes:
        thrust_n: ``(..., N)`` thrust per thruster, N; always within ``[lb, ub]``.
        wrench: ``(..., 3)`` achieved ``A @ thrust_n``: ``(f_x N, f_y N, tau N m)``.
        residual: ``(..., 3)`` ``b - wrench`` (``b`` replaced by 0 if not finite).
        residual_norm: ``(...)`` ``|W^(1/2) residual|``, N (weighted).
        saturated: ``(...)`` bool, ``b`` not reachable within the tolerance (or not finite).
        finite_demand: ``(...)`` bool, ``b`` had only finite entries.
        dual: ``(..., 3)`` multiplier ``lam`` of ``A x = b`` in the original units:
            ``thrust_n == clip(A' dual, lb, ub)``; reuse as ``dual0`` to warm start.
        iterations: ``(...)`` int32. With ``track_iterations``, the steps until the
            thrusts stopped moving (by more than ``settle_tol``; the budget if they
            never did); otherwise the budget.
        converged: ``(...)`` bool, the answer is certified to the tolerance: the
            demand is met (weighted residual within ``tolerance`` of one thruster's
            reach), or the duality gap of the projection onto the reachable set is
            within ``tolerance`` times the residual (no reachable wrench lies
            further towards ``b``). ``False``: the budget ran out (hard layouts in
            float32, docs/allocation.md) or the bounds were invalid.
        bounds_ok: ``(...)`` bool, ``lb <= ub`` held (only traced bounds can fail:
            concrete ones raise).
    """

    thrust_n: Float[Array, "*batch thrusters"]
    wrench: Float[Array, "*batch 3"]
    residual: Float[Array, "*batch 3"]
    residual_norm: Float[Array, "*batch"]
    saturated: Bool[Array, "*batch"]
    finite_demand: Bool[Array, "*batch"]
    dual: Float[Array, "*batch 3"]
    iterations: Int[Array, "*batch"]
    converged: Bool[Array, "*batch"]
    bounds_ok: Bool[Array, "*batch"]
