"""Fixed-work semismooth Newton on the 3-dimensional dual of thrust allocation.

This module is the numerical kernel behind :func:`formation.allocation.solve`. For
one *normalized* problem (see ``docs/allocation.md``; the caller folds the wrench
weights into ``A`` and ``b``)::

    min_x  x'x / 2   s.t.  A x = b,  lo <= x <= hi          (A is 3 x N)

it promises a dual ``lam`` (3,) such that ``x(lam) = clip(A' lam, lo, hi)`` is the
exact optimum when ``b`` is reachable and, when it is not, the point of the box
whose wrench is closest to ``b`` and, among those, of least norm; both to the
rounding of the dtype, after a *fixed* number of steps (``lax.fori_loop`` with a
static count: no data-dependent control flow).

Iteration. The dual function ``g(lam) = lam'b - sum_k phi_k(a_k' lam)`` is concave
and piecewise quadratic, with gradient ``b - A x(lam)``. Each step maximizes the
proximal model ``g(lam) - |lam - centre|^2 / (2 rho)``: a semismooth Newton
direction from the 3 x 3 system ``(A D A' + I / rho) d = b - A x - (lam - centre) / rho``
(``D`` flags the thrusters strictly inside their bounds; unrolled adjugate solve), then
the *exact* maximizer along ``d`` (the model's derivative along ``d`` is piecewise
linear with at most ``2 N`` kinks; all are evaluated at once, no sort; the search
is carried out in units of ``|d|`` so that a demand of 1e-30 does not underflow
float32). ``D`` is the derivative of ``clip`` as autodiff sees it (1/2 on a bound),
so derivatives through the iterations stay finite at ties (zero demand). With the
centre fixed this is the elastic problem ``min x'x/2 + rho |s|^2/2, A x + s = b``,
strongly concave in ``lam``, so Newton with exact line search converges; moving the
centre to the iterate (an augmented-Lagrangian / proximal-point update) removes the
``O(1/rho)`` bias, so a reachable ``b`` is matched exactly. When ``b`` is out of
reach each update pushes ``lam`` by ``rho (b - A x)`` along the outward normal of
the reachable set, which saturates exactly the thrusters facing it.

Layout ("structure of arrays"): every per-problem quantity is a Python list of
per-thruster (or per-axis) arrays with the batch as their shape, so the kernel is
written for one problem and broadcasts elementwise over any batch; XLA fuses each
step into a few SIMD loops. ``N`` is static (from the arrays' leading axis).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from formation.allocation.linalg3 import adjugate_solve3


#: Up to this many thrusters the line search is unrolled (see :func:`exact_step`).
UNROLL_MAX_THRUSTERS = 8


# The Newton matrix ``A D A'`` uses ``D_k = d clip(z_k, lo_k, hi_k) / dz_k`` as JAX
# differentiates ``jnp.clip``: 1 inside, 0 outside, 1/2 exactly on a bound (JAX's
# 1/4 at ``lo = hi = z`` is taken as 1/2: a fixed thruster, measure zero). So it is
# the Jacobian of the thrusts that autodiff sees. That matters at ties: at zero
# demand every thrust sits exactly on its bound (``z = lo = 0``), and a ``D`` of
# zeros there (where autodiff sees 1/2) made the derivative through the iterations
# grow by about ``rho`` a step, to 1e70. With it, the derivative at ``b = 0`` is the
# average of the one-sided ones (``A J = I``: the wrench follows the demand).


def _dot3(col, v):
    """``col' v`` for a column (3 arrays) and a 3-vector (3 arrays)."""
    return col[0] * v[0] + col[1] * v[1] + col[2] * v[2]


def safe_norm3(v) -> jnp.ndarray:
    """``|v|`` of a 3-vector (three arrays), scaled so it neither under- nor
    overflows, and with a finite (zero) derivative at ``v = 0``."""
    big = jnp.maximum(jnp.maximum(jnp.abs(v[0]), jnp.abs(v[1])), jnp.abs(v[2]))
    nz = big > 0
    safe = jnp.where(nz, big, 1)
    ssq = (v[0] / safe) ** 2 + (v[1] / safe) ** 2 + (v[2] / safe) ** 2
    return jnp.where(nz, safe * jnp.sqrt(jnp.where(nz, ssq, 1)), 0)


def _ray(z, q, qh, lo, hi):
    """Kinks of the ray ``z + alpha q`` (alpha a multiple of the Newton step ``d``).

    On the ray, ``clip(z_k + alpha q_k, lo_k, hi_k) = z_k + q_k clamp(alpha, enter_k,
    leave_k)``: thruster ``k`` is inside its bounds for ``alpha`` in ``[enter_k,
    leave_k]``. Returns ``(enter, leave, s)`` with ``s_k = qh_k^2`` (``qh = q / |d|``).
    """
    # Kinks are kept finite: a thruster far outside its bounds on a ray that hardly
    # moves it (|q| ~ 1e-36 in float32) has (lo - z) / q beyond the largest float,
    # and an infinite kink made psi = inf - inf (NaN thrust: 1 of 131,072 random
    # out-of-reach float32 demands, a layout read from float64 with 1e-16 entries).
    # Kinks beyond 1 / sqrt(tiny) steps (9e18 in float32) are never reached.
    big = 1 / jnp.sqrt(jnp.finfo(jnp.result_type(q[0])).tiny)
    enter, leave, s = [], [], []
    for k in range(len(z)):
        nz = jnp.abs(q[k]) >= jnp.finfo(jnp.result_type(q[k])).tiny  # 1 / q finite
        rq = jnp.where(nz, 1 / jnp.where(nz, q[k], 1), 0)
        t_lo = jnp.clip((lo[k] - z[k]) * rq, -big, big)
        t_hi = jnp.clip((hi[k] - z[k]) * rq, -big, big)
        enter.append(jnp.where(nz, jnp.minimum(t_lo, t_hi), 0))
        leave.append(jnp.where(nz, jnp.maximum(t_lo, t_hi), 0))
        s.append(qh[k] * qh[k])
    return enter, leave, s


def _clamp(t, lo, hi):
    """``clip(t, lo, hi)`` for ``lo <= hi`` as two compares and two selects: the
    NaN-propagating ``min``/``max`` that ``jnp.clip`` lowers to cost more on
    XLA:CPU, and the kink loop of :func:`exact_step` has ``2 N^2`` of them (no NaN
    reaches it: kinks are finite). Only for values that no derivative flows
    through (its derivative at a tie differs from ``jnp.clip``'s 1/2)."""
    return jnp.where(t < lo, lo, jnp.where(t > hi, hi, t))


def exact_step(z, q, qh, lo, hi, slope, prox):
    """Exact maximizer ``alpha >= 0`` of the proximal dual model along ``lam + alpha d``.

    The model's derivative along the ray, divided by ``|d|^2`` so that it is of order
    one whatever the size of ``d`` (a demand of 1e-30 N gives ``|d|^2`` far below
    float32's smallest number), is the non-increasing, piecewise-linear
    ``psi(alpha) = slope - alpha prox - sum_k qh_k^2 (clamp(alpha, enter_k, leave_k)
    - clamp(0, enter_k, leave_k))``. It is evaluated at every kink; the root lies on
    the segment after the last kink with ``psi >= 0``, where ``psi`` is linear with
    the slope of the thrusters free there.

    Args:
        z, q, qh, lo, hi: lists of ``N`` arrays: ``A' lam``, ``A' d``, ``A' d / |d|``
            and the bounds.
        slope: ``psi(0) = d' grad / |d|^2`` (non-negative for a Newton direction).
        prox: ``1 / rho`` (positive).

    Returns:
        The step length ``alpha`` (batch shape), in multiples of ``d``.
    """
    n = len(z)
    enter, leave, s = _ray(z, q, qh, lo, hi)
    # psi(t) = c - t prox - sum_k s_k clamp(t, enter_k, leave_k): 3 flops a term.
    c = slope
    for k in range(n):
        c = c + s[k] * jnp.clip(0, enter[k], leave[k])
    # psi at every kink. Fully unrolled (N^2 scalar terms) for small N; beyond, a
    # rolled loop over kinks: XLA:CPU's compile time explodes on larger unrolled
    # graphs (6 min for N = 12), the rolled loop compiles fast but runs ~10x slower.
    alpha_lo = jnp.zeros_like(slope)
    if n <= UNROLL_MAX_THRUSTERS:
        for t in enter + leave:
            psi = c - t * prox
            for k in range(n):
                psi = psi - s[k] * _clamp(t, enter[k], leave[k])
            alpha_lo = jnp.where((t > 0) & (psi >= 0), jnp.maximum(alpha_lo, t), alpha_lo)
    else:
        e_all, l_all, s_all = jnp.stack(enter), jnp.stack(leave), jnp.stack(s)

        def at_kinks(kinks):
            def at_kink(j, best):
                t = kinks[j]
                psi = c - t * prox - jnp.sum(s_all * jnp.clip(t[None], e_all, l_all), axis=0)
                return jnp.where((t > 0) & (psi >= 0), jnp.maximum(best, t), best)

            return at_kink

        alpha_lo = jax.lax.fori_loop(0, n, at_kinks(e_all), alpha_lo)
        alpha_lo = jax.lax.fori_loop(0, n, at_kinks(l_all), alpha_lo)
    # psi is linear after alpha_lo up to the next kink, with the slope of the
    # thrusters free there (prox > 0, so the slope never vanishes)
    psi_lo = c - alpha_lo * prox
    slope_lo = prox
    for k in range(n):
        psi_lo = psi_lo - s[k] * jnp.clip(alpha_lo, enter[k], leave[k])
        free = (enter[k] <= alpha_lo) & (alpha_lo < leave[k])
        slope_lo = slope_lo + jnp.where(free, s[k], 0)
    return alpha_lo + jnp.maximum(psi_lo, 0) / slope_lo


def guarded_step(z, q, qh, lo, hi, slope, prox, inv_size):
    """Cheap step for the augmented-Lagrangian blocks: the full Newton step unless it
    overshoots the maximizer along ``d``, else the root of the chord of ``psi`` on
    ``[0, 1]`` (same arguments and scaling as :func:`exact_step`, and ``inv_size =
    1 / |d|``; ``O(N)`` instead of ``O(N^2)``).
    """
    # psi(1) = slope - prox - sum_k qh_k (clip(z_k + q_k) - x_k) / |d|, with
    # |d| = q_k / qh_k (no division per thruster; x_k = clip(z_k))
    psi1 = slope - prox
    for k in range(len(z)):
        moved = jnp.clip(z[k] + q[k], lo[k], hi[k]) - jnp.clip(z[k], lo[k], hi[k])
        psi1 = psi1 - qh[k] * moved * inv_size
    drop = slope - psi1
    chord = jnp.where(drop > 0, slope / jnp.where(drop > 0, drop, 1), 1)
    return jnp.where(psi1 >= 0, 1, jnp.clip(chord, 0, 1))


def proximal_model(a, b, lo, hi, lam, centre, rho: float):
    """The proximal dual model ``g(lam) - |lam - centre|^2 / (2 rho)`` that the first
    block of :func:`dual_newton` maximizes (``g(lam) = lam'b - sum_k phi_k(a_k' lam)``,
    ``phi_k(z) = z x - x^2 / 2`` at ``x = clip(z, lo_k, hi_k)``); used to pick the
    better of two starting points.

    Args:
        a: ``(3, N, ...)``; b, lam, centre: ``(3, ...)``; lo, hi: ``(N, ...)``.

    Returns:
        ``(...)`` the model's value.
    """
    z = jnp.sum(a * lam[:, None], axis=0)
    x = jnp.clip(z, lo, hi)
    dist = lam - centre
    return jnp.sum(lam * b, axis=0) - jnp.sum(z * x - x * x / 2, axis=0) - jnp.sum(dist * dist, axis=0) / (2 * rho)


def _apply(lam, pend):
    """``lam + alpha d`` for a pending step ``pend = (alpha, d_0, d_1, d_2)``."""
    return tuple(lam[j] + pend[0] * pend[1 + j] for j in range(3))


def dual_newton(a, b, lo, hi, lam0, *, rho: float, iterations: int, first: int, inner: int, settle_tol: float, searched: int | None = None, track: bool = True, centre0=None):
    """Run ``iterations`` proximal semismooth Newton steps from ``lam0``.

    The proximal centre is ``centre0`` (default ``lam0``) for the first ``first`` steps, then moves to the
    current iterate every ``inner`` steps (an augmented-Lagrangian update): the
    first block solves the elastic problem with weight ``rho``; each later block
    removes most of what is left of its ``O(1/rho)`` error.

    Args:
        a: ``(3, N, ...)`` normalized wrench matrix; its trailing axes broadcast
            against the batch (size 1 to share one matrix).
        b: ``(3, ...)`` normalized demand.
        lo, hi: ``(N, ...)`` normalized bounds, ``lo <= hi``.
        lam0: ``(3, ...)`` starting dual.
        centre0: ``(3, ...)`` proximal centre of the first block (default ``lam0``).
        rho: proximal weight (static). Larger is closer to plain Newton.
        iterations: number of steps (static).
        first: steps before the first move of the proximal centre (static).
        inner: steps between later moves of the proximal centre (static).
        settle_tol: diagnostic only: a step that moves no thrust by more than this
            does not count in ``used``.
        searched: the first ``searched`` steps use :func:`exact_step`; later ones
            :func:`guarded_step` (default: all searched).
        track: compute ``used`` (otherwise it is ``iterations``).

    Returns:
        ``(lam, z, used)``: final dual ``(3, ...)``, ``z = A' lam`` ``(N, ...)`` (the
        thrusts are ``clip(z, lo, hi)``; the caller clips in its own units so the
        bounds hold exactly), and ``used`` (int32), one plus the index of the last
        step that moved some thrust by more than ``settle_tol`` (0 if none did).
    """
    n = a.shape[1]
    dtype = b.dtype
    batch = jnp.broadcast_shapes(b.shape[1:], lo.shape[1:], hi.shape[1:], a.shape[2:])
    cols = [(a[0, k], a[1, k], a[2, k]) for k in range(n)]
    grams = [(c[0] * c[0], c[0] * c[1], c[0] * c[2], c[1] * c[1], c[1] * c[2], c[2] * c[2]) for c in cols]
    # The bounds' rows are sliced where they are used (inside the loop and its
    # cond), not once outside: sliced outside, XLA copied each of the 2 N rows
    # into a buffer of its own for the loop (measured, issue 15, third round).
    def rows(v):
        return [v[k] for k in range(n)]
    inv_rho = jnp.asarray(1.0 / rho, dtype)
    one, half, zero = (jnp.asarray(v, dtype) for v in (1.0, 0.5, 0.0))

    def thrusts(lam):
        z = [_dot3(c, lam) for c in cols]
        lo_k, hi_k = rows(lo), rows(hi)
        return z, [jnp.clip(z[k], lo_k[k], hi_k[k]) for k in range(n)]

    def gradient(x, lam, centre):
        """Gradient of the proximal model: wrench residual minus the proximal pull."""
        gp = [b[j] - inv_rho * (lam[j] - centre[j]) for j in range(3)]
        for k in range(n):
            gp = [gp[j] - cols[k][j] * x[k] for j in range(3)]
        return gp

    def search_inputs(lam, d, inv_size, centre):
        """The line search's arguments, from the per-problem 3-vectors only."""
        z, x = thrusts(lam)
        gp = gradient(x, lam, centre)
        dh = [dj * inv_size for dj in d]
        q = [_dot3(c, d) for c in cols]
        qh = [_dot3(c, dh) for c in cols]
        slope = (dh[0] * gp[0] + dh[1] * gp[1] + dh[2] * gp[2]) * inv_size
        return z, q, qh, rows(lo), rows(hi), slope, inv_rho, inv_size

    def exact(*v):
        return exact_step(*search_inputs(*v)[:-1])

    def guarded(*v):
        return guarded_step(*search_inputs(*v))

    searched = iterations if searched is None else min(searched, iterations)

    # The carry holds the iterate *before* its pending step ``lam + alpha d`` (``pend
    # = (alpha, d)``), applied at the start of the next step. So ``alpha`` is a value
    # of the loop's state: XLA:CPU has no multi-output fusion, and when the step
    # was applied in the same body it inlined the whole line search (2 N kinks of
    # N terms) into each of the three fusions that update ``lam``, computing it 4
    # times (measured: half the run time, 40 % of the optimized HLO).
    def body(i, carry):
        lam, pend, centre, x_prev, used = carry
        lam = _apply(lam, pend)
        move = (i >= first) & ((i - first) % inner == 0)
        centre = tuple(jnp.where(move, lam[j], centre[j]) for j in range(3))
        z, x = thrusts(lam)
        if track:
            moved = jnp.zeros(batch, bool)
            for k in range(n):
                moved = moved | (jnp.abs(x[k] - x_prev[k]) > settle_tol)
            used = jnp.where(moved, i, used)  # x_i differs from x_(i-1): step i-1 counted
        lo_k, hi_k = rows(lo), rows(hi)
        # Materialized once per step: the thrusts x, the Newton matrix's D_k, and the
        # assembled H and gradient are divided by ``unit``, a runtime 1 that XLA
        # cannot fold (x / 1 is exact, its derivative 1). A division is what XLA:CPU
        # keeps in memory instead of copying its cheap producers into every consumer;
        # without it each of the fusions that solve for d (and refine) recomputed
        # the whole assembly (measured: 6-12 % of the run time, issue 15, third round).
        unit = jnp.sign(jnp.abs(lo_k[0]) + 1)
        x = [xk / unit for xk in x]
        gp = gradient(x, lam, centre)
        h = [jnp.zeros(batch, dtype) + (inv_rho if m in (0, 3, 5) else 0) for m in range(6)]
        for k in range(n):
            # D_k = d clip / dz: 1 inside, 1/2 on a bound (see above), 0 outside
            free = (z[k] > lo_k[k]) & (z[k] < hi_k[k])
            tie = (z[k] == lo_k[k]) | (z[k] == hi_k[k])
            dk = jnp.where(free, one, jnp.where(tie, half, zero)) / unit
            h = [h[m] + dk * grams[k][m] for m in range(6)]
        d = adjugate_solve3(tuple(hm / unit for hm in h), tuple(g / unit for g in gp))
        # Line search in units of |d|: |d|^2 underflows float32 for tiny demands.
        size = safe_norm3(d)
        # A step below the dtype's smallest normal number counts as none: 1 / size
        # overflowed to inf for a subnormal |d| and the search returned NaN (float32,
        # an out-of-reach demand at its elastic optimum, 1 of 131,072 random ones)
        moving = size >= jnp.finfo(dtype).tiny
        inv_size = jnp.where(moving, 1 / jnp.where(moving, size, 1), 0)
        # One loop, the kind of step chosen by the (scalar) step index: a second
        # loop would repeat the whole Newton assembly, and the branches of the cond
        # keep their outputs in memory, so neither XLA nor autodiff's transposed
        # loop copies the line search into its consumers (measured: the Jacobian's
        # optimized HLO 18 -> 4.5 MB, its compile 37 -> 17 s CPU; run time +10 %).
        # The cond takes only per-problem 3-vectors (and the bounds) and rebuilds
        # the per-thruster z = A' lam, q = A' d inside: passing z, q, q / |d| made
        # XLA write 24 per-thruster arrays per step for it (issue 15, third round).
        line_search = (lam, tuple(d), inv_size, centre)
        if searched == iterations:
            alpha = exact(*line_search)
        else:
            alpha = jax.lax.cond(i < searched, exact, guarded, *line_search)
        # d = 0 (converged): alpha = 1, a constant, so derivatives flow through d.
        alpha = jnp.where(moving, alpha, 1)
        return lam, (alpha, *d), centre, (tuple(x) if track else x_prev), used

    lam0 = tuple(jnp.broadcast_to(lam0[j], batch).astype(dtype) for j in range(3))
    b = [jnp.broadcast_to(b[j], batch) for j in range(3)]
    _, x0 = thrusts(lam0)
    x0 = tuple(jnp.broadcast_to(xk, batch) for xk in x0) if track else ()
    centre0 = lam0 if centre0 is None else tuple(jnp.broadcast_to(centre0[j], batch).astype(dtype) for j in range(3))
    none = jnp.zeros(batch, dtype)
    carry = (lam0, (none, none, none, none), centre0, x0, jnp.zeros(batch, jnp.int32))
    carry = jax.lax.fori_loop(0, iterations, body, carry)
    lam, pend, _, x_last, used = carry
    lam = _apply(lam, pend)
    z, x = thrusts(lam)
    if track:
        moved = jnp.zeros(batch, bool)
        for k in range(n):
            moved = moved | (jnp.abs(x[k] - x_last[k]) > settle_tol)
        used = jnp.where(moved, iterations, used)
    else:
        used = jnp.full(batch, iterations, jnp.int32)
    z = jnp.stack([jnp.broadcast_to(zk, batch) for zk in z])
    return jnp.stack(lam), z, used


def optimality_gap(v, x, lo, hi):
    """Duality gap of the projection of ``b`` onto the reachable set at ``x``.

    With ``v = A' (b - A x)``, ``sum_k max(v_k, 0) (hi_k - x_k) + max(-v_k, 0) (x_k - lo_k)``
    is ``max_{c in Z} r'c - r'A x`` for ``r = b - A x``: non-negative, and zero iff
    ``A x`` is the reachable wrench closest to ``b``. Since ``x = clip(A' lam)`` is
    always the least-norm thrust for its own wrench, a zero gap means ``x`` solves
    the whole (lexicographic) problem, reachable ``b`` or not. (Used in tests.)

    Args:
        v: ``(N, ...)`` ``A' (b - A x)``.
        x, lo, hi: ``(N, ...)``.

    Returns:
        ``(...)`` the gap.
    """
    return jnp.sum(jnp.maximum(v, 0) * (hi - x) + jnp.maximum(-v, 0) * (x - lo), axis=0)
