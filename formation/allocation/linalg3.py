"""Unrolled 3 x 3 linear algebra for the allocator's dual (batch in every entry).

Promises: :func:`gram_products` (the six distinct entries of ``a_k a_k'`` per
column), :func:`cholesky_solve3` and :func:`adjugate_solve3` (solve ``H d = r``
for a symmetric positive definite ``H`` given by its six entries), all written
entry by entry so that they broadcast over any batch shape and XLA fuses them
into elementwise loops.
"""

from __future__ import annotations

import jax.numpy as jnp


def gram_products(a: jnp.ndarray) -> tuple:
    """Upper triangle of ``a_k a_k'`` for every column, for assembling ``A D A'``.

    Args:
        a: ``(3, N, ...)`` matrix (batch trailing).

    Returns:
        Six ``(N, ...)`` arrays: entries ``00, 01, 02, 11, 12, 22``. Separate
        arrays, not one stacked ``(6, N, ...)`` buffer: at a few problems that
        buffer alone keeps XLA:CPU from running the solve's branch on one
        thread (its 512-byte rule; ``docs/performance.md``).
    """
    a0, a1, a2 = a[0], a[1], a[2]
    return a0 * a0, a0 * a1, a0 * a2, a1 * a1, a1 * a2, a2 * a2


def cholesky_solve3(h: tuple, r: tuple) -> tuple:
    """Solve ``H d = r`` for symmetric positive definite 3 x 3 ``H``, unrolled.

    Args:
        h: six arrays ``(h00, h01, h02, h11, h12, h22)`` (any common shape).
        r: three arrays, the right-hand side.

    Returns:
        Three arrays, ``d``. Pivots are floored at the dtype's tiny so a singular
        ``H`` gives a large but finite ``d`` rather than NaN.
    """
    h00, h01, h02, h11, h12, h22 = h
    tiny = jnp.finfo(jnp.result_type(h00)).tiny
    l00 = jnp.sqrt(jnp.maximum(h00, tiny))
    l10 = h01 / l00
    l20 = h02 / l00
    l11 = jnp.sqrt(jnp.maximum(h11 - l10 * l10, tiny))
    l21 = (h12 - l20 * l10) / l11
    l22 = jnp.sqrt(jnp.maximum(h22 - l20 * l20 - l21 * l21, tiny))
    y0 = r[0] / l00
    y1 = (r[1] - l10 * y0) / l11
    y2 = (r[2] - l20 * y0 - l21 * y1) / l22
    d2 = y2 / l22
    d1 = (y1 - l21 * d2) / l11
    d0 = (y0 - l10 * d1 - l20 * d2) / l00
    return d0, d1, d2


def _adjugate_apply(h: tuple, r: tuple) -> tuple:
    """``adj(H) r / det(H)`` for symmetric ``H`` (six entries)."""
    h00, h01, h02, h11, h12, h22 = h
    c00 = h11 * h22 - h12 * h12
    c01 = h02 * h12 - h01 * h22
    c02 = h01 * h12 - h02 * h11
    c11 = h00 * h22 - h02 * h02
    c12 = h01 * h02 - h00 * h12
    c22 = h00 * h11 - h01 * h01
    det = h00 * c00 + h01 * c01 + h02 * c02
    return (
        (c00 * r[0] + c01 * r[1] + c02 * r[2]) / det,
        (c01 * r[0] + c11 * r[1] + c12 * r[2]) / det,
        (c02 * r[0] + c12 * r[1] + c22 * r[2]) / det,
    )


def adjugate_solve3(h: tuple, r: tuple) -> tuple:
    """Solve ``H d = r`` for symmetric positive definite 3 x 3 ``H`` by its adjugate,
    ``d = adj(H) r / det(H)``, plus one step of iterative refinement: the Newton
    step's solve inside the allocator's loop.

    Against :func:`cholesky_solve3` it has no square root and its only divisions
    are by ``det``. That matters to XLA:CPU, which materializes every division and
    square root (they are "expensive" and not copied into their consumers) but
    copies the cheap Newton assembly into each: with the Cholesky, the assembly of
    ``H`` (eight thrusters' ``D_k`` and Gram terms) was recomputed in about ten
    fusions of each step, each reading the per-thruster arrays; with the adjugate
    it is computed in the three fusions that make ``d`` (docs/allocation.md,
    issue 15, third round). The cofactors cancel when ``H`` is close to
    ``I / rho`` plus a low-rank ``A D A'``: without the refinement one float32
    out-of-reach demand in 65,536 was 1.7e-3 N off (5e-5 N with the Cholesky);
    with it, none more than the Cholesky kernel's worst.

    Args:
        h: six arrays ``(h00, h01, h02, h11, h12, h22)`` (any common shape).
        r: three arrays, the right-hand side.

    Returns:
        Three arrays, ``d``.
    """
    h00, h01, h02, h11, h12, h22 = h
    d = _adjugate_apply(h, r)
    res = (
        r[0] - (h00 * d[0] + h01 * d[1] + h02 * d[2]),
        r[1] - (h01 * d[0] + h11 * d[1] + h12 * d[2]),
        r[2] - (h02 * d[0] + h12 * d[1] + h22 * d[2]),
    )
    e = _adjugate_apply(h, res)
    return d[0] + e[0], d[1] + e[1], d[2] + e[2]
