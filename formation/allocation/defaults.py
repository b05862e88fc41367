"""Defaults of :func:`formation.allocation.solve`, each with its evidence.

Promises: :data:`DEFAULTS` (per-dtype proximal weight, tolerances and demand
clamp), :func:`default_schedule` (the static Newton budget for ``N`` thrusters),
:func:`default_weights` (the wrench-error weights ``(1, 1, 1 / L^2)``, ``L`` the
RMS torque arm of the layout, floored at :data:`MIN_TORQUE_ARM_M`) and
:data:`PAPER_FAST_F64`; the measurements behind every number are in
``docs/allocation.md`` ("Convergence evidence", "Hard layouts").
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

#: Per-dtype defaults (evidence in docs/allocation.md): proximal weight ``rho``
#: (normalized units), settle tolerance of the ``iterations`` diagnostic, saturation
#: tolerance on the normalized residual, demand clamp (in reaches). The Newton
#: budget is :func:`default_schedule`.
DEFAULTS = {
    "float64": dict(rho=1e7, settle_tol=1e-12, tolerance=1e-7, max_demand=1e6),
    "float32": dict(rho=1e3, settle_tol=1e-6, tolerance=1e-4, max_demand=1e3),
}

#: Floor of the torque arm ``L`` in :func:`default_weights`, m: 1 mm, a hundred times
#: below the paper's 0.14 m arm, so the torque weight is at most 1e6 (a layout whose
#: torque arms are rounding noise, 1e-17 m, would otherwise weigh torque by 1e34
#: and spend all its thrust on a torque it cannot make). docs/allocation.md.
MIN_TORQUE_ARM_M = 1e-3

#: A shorter float64 budget validated on the paper's layout only (10,000 random
#: faulted demands, docs/allocation.md); pass as ``solve(..., **PAPER_FAST_F64)``.
PAPER_FAST_F64 = dict(iterations=8, first=5, inner=2, searched=5, rho=1e5)


def default_schedule(n_thrusters: int, dtype) -> dict:
    """Default static Newton budget for ``N`` thrusters.

    float64: ``first = searched = max(8, N)`` line-searched steps on the elastic
    problem, then two augmented-Lagrangian blocks of two full Newton steps
    (validated on random layouts of 5, 8 and 12 thrusters). float32: ``max(6, N - 2)``
    searched steps then two blocks of two guarded steps (validated on the paper's
    layout only).

    Returns:
        ``dict(iterations=..., first=..., inner=..., searched=...)``.
    """
    if dtype == jnp.float64:
        first = max(8, n_thrusters)
        return dict(iterations=first + 4, first=first, inner=2, searched=first)
    first = max(6, n_thrusters - 2)
    return dict(iterations=first + 4, first=first, inner=2, searched=first)


def default_weights(a: Float[ArrayLike, "*batch 3 thrusters"]) -> Float[Array, "*batch 3"]:
    """``(1, 1, 1 / L^2)`` with ``L`` the RMS torque arm of the columns of ``a``.

    Args:
        a: ``(..., 3, N)`` wrench matrix (rows N, N, N m per N of thrust).

    Returns:
        ``(..., 3)`` weights; ``L`` is floored at :data:`MIN_TORQUE_ARM_M` and falls
        back to 1 m for a layout with no torque (or no force) at all, where the
        weight cannot change the answer.
    """
    a = jnp.asarray(a)
    force2 = jnp.sum(a[..., 0, :] ** 2 + a[..., 1, :] ** 2, axis=-1)
    torque2 = jnp.sum(a[..., 2, :] ** 2, axis=-1)
    ok = (force2 > 0) & (torque2 > 0)
    arm2 = jnp.where(ok, torque2 / jnp.where(ok, force2, 1), 1)
    arm2 = jnp.maximum(arm2, MIN_TORQUE_ARM_M**2)
    one = jnp.ones_like(arm2)
    return jnp.stack([one, one, 1 / arm2], axis=-1)
