"""Batched, exact thrust allocation in JAX: :func:`solve` and :func:`allocate`.

Promise. For each problem in a batch, with ``A`` the ``3 x N`` wrench matrix and
``W = diag(weights)`` over ``(f_x, f_y, tau)``:

* if the demand ``b`` is reachable, ``thrust_n`` is the optimum of the paper's
  problem ``min x'x  s.t.  A x = b,  lb <= x <= ub``;
* if it is not, ``thrust_n`` minimizes ``|W^(1/2) (A x - b)|^2`` over the box and,
  among those minimizers, ``x'x`` (the reachable wrench closest to ``b``, with the
  least thrust); ``saturated`` is then ``True``;
* bounds always hold exactly (``thrust_n`` is a ``clip``);
* a demand with a NaN or infinite entry commands nothing: ``thrust_n`` is the least
  thrust the bounds allow (zero, except stuck-open thrusters), ``residual`` is
  taken against ``b = 0``, ``finite_demand = False`` and ``saturated = True``;
  nothing returned is NaN;
* a demand larger than ``max_demand`` times the reach of the thrusters is pulled
  radially (in the weighted norm) to that size before solving;
* the answer is homogeneous down to tiny demands: a demand of 1e-30 N in float32
  gets thrust in proportion (the line search works in units of the step);
* ``converged`` certifies the answer (the wrench met, or a duality gap that says
  no reachable wrench is closer); where it is ``False`` the fixed budget ran out;
* ``lb > ub`` raises ``ValueError`` when the bounds are concrete; traced bounds
  cannot raise, so those problems return ``thrust_n = lb``, ``bounds_ok = False``
  and ``converged = False``;
* derivatives (``jax.jacobian``, ``jax.grad``) are finite everywhere, zero
  demand included, and match finite differences where the active set is fixed.

Work is fixed: ``iterations`` steps of :func:`formation.allocation.dual_newton.dual_newton`
under ``jit``, whatever the data. Float32 and float64 follow the input dtype.

Default weights: ``(1, 1, 1 / L^2)`` with ``L`` the RMS torque arm of the layout
(``sqrt(sum_k A_tau,k^2 / sum_k (A_x,k^2 + A_y,k^2))``, 0.14 m for the paper's
Slider), so a torque error of ``L`` N m counts as much as a 1 N force error; ``L``
is floored at :data:`MIN_TORQUE_ARM_M`. The defaults and their evidence live in
:mod:`formation.allocation.defaults`, the result type in
:mod:`formation.allocation.result`; both are re-exported here.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from formation.allocation.batching import all0, chunked, from_internal, max0, norm0, sum0, to_internal
from formation.allocation.defaults import DEFAULTS, MIN_TORQUE_ARM_M, PAPER_FAST_F64, default_schedule, default_weights
from formation.allocation.dual_newton import dual_newton, proximal_model
from formation.allocation.linalg3 import cholesky_solve3, gram_products
from formation.allocation.primitive import in_batched_trace, solve_traced
from formation.allocation.result import AllocationResult
from formation.params import ThrusterParams
from formation.thrusters import nominal_wrench_matrix


def _any_tracer(*args) -> bool:
    """Whether any argument is a JAX tracer (``solve`` is being traced)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(args))


def _check_bounds(lb, ub) -> None:
    """Raise ``ValueError`` if concrete bounds have ``lb > ub`` anywhere (traced
    bounds are checked inside: ``bounds_ok``)."""
    try:
        lo, hi = np.asarray(lb), np.asarray(ub)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return
    try:
        bad = np.broadcast_to(lo > hi, np.broadcast_shapes(lo.shape, hi.shape))
    except ValueError:
        return  # shapes do not broadcast: solve reports that
    if np.any(bad):
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        lo_v = lo[where[-lo.ndim:]] if lo.ndim else lo
        hi_v = hi[where[-hi.ndim:]] if hi.ndim else hi
        raise ValueError(
            f"thrust bounds: lb > ub at index {where} (lb = {float(lo_v)!r} N, ub = {float(hi_v)!r} N) "
            f"and {int(np.sum(bad)) - 1} other entries; a stuck-open thruster has lb = ub"
        )


def solve(
    a: Float[ArrayLike, "*batch 3 thrusters"],
    b: Float[ArrayLike, "*batch 3"],
    lb: Float[ArrayLike, "*batch thrusters"] | float,
    ub: Float[ArrayLike, "*batch thrusters"] | float,
    *,
    weights: Float[ArrayLike, "*batch 3"] | None = None,
    dual0: Float[ArrayLike, "*batch 3"] | None = None,
    iterations: int | None = None,
    first: int | None = None,
    inner: int | None = None,
    rho: float | None = None,
    tolerance: float | None = None,
    max_demand: float | None = None,
    settle_tol: float | None = None,
    searched: int | None = None,
    track_iterations: bool = False,
    chunk: int | None = 4096,
) -> AllocationResult:
    """Allocate wrench demands to thrusters, exactly, for a batch of problems.

    All array arguments broadcast over their leading (batch) axes; a single ``a``
    is shared by a batch of ``b`` without being copied. Jitted (the keyword
    options are static); callable inside ``jit``, ``vmap`` and ``grad``.

    Args:
        a: ``(..., 3, N)`` wrench per unit thrust, rows ``(f_x N, f_y N, tau N m)``.
        b: ``(..., 3)`` demanded wrench.
        lb, ub: ``(..., N)`` (or scalars) thrust bounds, N, ``lb <= ub`` (else
            ``ValueError`` when concrete; see ``bounds_ok`` when traced). A failed
            thruster has ``ub = 0``; a stuck-open one ``lb = ub`` = its thrust.
        weights: ``(..., 3)`` positive weights of the wrench error when ``b`` is out
            of reach; default :func:`default_weights` of ``a``.
        dual0: ``(..., 3)`` warm start (a previous result's ``dual``). The solver
            starts from whichever of ``dual0`` and its cold guess ``2 (A W A')^-1 W b``
            scores higher on the first block's model, whose centre is always the cold
            guess, so a warm start is never worse than a cold one
            (docs/allocation.md#warm-start).
        iterations: static Newton budget; default :func:`default_schedule`.
        first: static; Newton steps on the elastic problem before the first
            augmented-Lagrangian update.
        inner: static; Newton steps between later augmented-Lagrangian updates.
        rho: static proximal weight (normalized units); default per dtype.
        tolerance: static; ``saturated`` when the weighted residual exceeds it times
            the reach of one full thruster; also the ``converged`` tolerance.
            Default per dtype.
        max_demand: static; demands beyond this many reaches are clamped radially.
        searched: static; how many of the first steps use the exact line search
            (the later, augmented-Lagrangian steps take the full Newton step).
        settle_tol: static, diagnostic only: thrust change (normalized) below which
            a step does not count in ``iterations``.
        track_iterations: static; count the steps until the thrusts settle (costs
            a little per step). Off: ``iterations`` is the budget.
        chunk: static; batches larger than this are solved ``chunk`` problems at a
            time (``lax.map``), which keeps the working set in cache. ``None``: all
            at once.

    Returns:
        :class:`AllocationResult` with batch shape the broadcast of the inputs'.

    Raises:
        ValueError: bad shapes, or concrete ``lb > ub``.
    """
    _check_bounds(lb, ub)
    # Inside another trace (the world's step under jit and vmap) the jit of
    # _solve would trace it into a program of its own, then batch that
    # program once per vmap level; called plainly, the same operations are
    # batched as they are traced (the sweep's trace: measured in docs/sweeps.md).
    # Inside primitive.batched_trace (the sweep's chunk program) it is one
    # primitive instead, traced once at the whole batch's shape when lowered.
    options = dict(iterations=iterations, first=first, inner=inner, rho=rho, tolerance=tolerance, max_demand=max_demand, settle_tol=settle_tol, searched=searched, track_iterations=track_iterations, chunk=chunk)
    if not _any_tracer(a, b, lb, ub, weights, dual0):
        return _solve(a, b, lb, ub, weights=weights, dual0=dual0, **options)
    if in_batched_trace():
        return solve_traced(_solve, a, b, lb, ub, weights, dual0, options)
    return _solve.__wrapped__(a, b, lb, ub, weights=weights, dual0=dual0, **options)


@functools.partial(jax.jit, static_argnames=("iterations", "first", "inner", "rho", "tolerance", "max_demand", "settle_tol", "searched", "track_iterations", "chunk"))
def _solve(a, b, lb, ub, *, weights, dual0, iterations, first, inner, rho, tolerance, max_demand, settle_tol, searched, track_iterations, chunk) -> AllocationResult:
    """:func:`solve` after the concrete checks (same arguments)."""
    a = jnp.asarray(a)
    dtype = jnp.result_type(a, b)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    cfg = dict(DEFAULTS["float64" if dtype == jnp.float64 else "float32"])
    cfg.update(default_schedule(jnp.shape(a)[-1], dtype))
    iterations = cfg["iterations"] if iterations is None else iterations
    first = cfg["first"] if first is None else first
    inner = cfg["inner"] if inner is None else inner
    rho = cfg["rho"] if rho is None else rho
    tolerance = cfg["tolerance"] if tolerance is None else tolerance
    max_demand = cfg["max_demand"] if max_demand is None else max_demand
    settle_tol = cfg["settle_tol"] if settle_tol is None else settle_tol
    searched = cfg["searched"] if searched is None else searched

    a = a.astype(dtype)
    if a.ndim < 2 or a.shape[-2] != 3:
        raise ValueError(f"a must have shape (..., 3, N), got {a.shape}")
    n = a.shape[-1]
    b = jnp.asarray(b, dtype)
    if b.shape[-1:] != (3,):
        raise ValueError(f"b must have shape (..., 3), got {b.shape}")
    lb = jnp.asarray(lb, dtype)
    ub = jnp.asarray(ub, dtype)
    lb = lb if lb.ndim else jnp.broadcast_to(lb, (n,))
    ub = ub if ub.ndim else jnp.broadcast_to(ub, (n,))
    w = default_weights(a) if weights is None else jnp.asarray(weights, dtype)
    args = [a, b, lb, ub, w] + ([] if dual0 is None else [jnp.asarray(dual0, dtype)])
    tails = [(3, n), (3,), (n,), (n,), (3,), (3,)]
    batch_shape = jnp.broadcast_shapes(*[x.shape[: x.ndim - len(t)] for x, t in zip(args, tails)])
    a_i, b_i, lb_i, ub_i, w_i, *rest = [to_internal(x, batch_shape, t) for x, t in zip(args, tails)]

    # Normalize: rows by sqrt(w), columns to unit RMS norm, thrust by its largest bound.
    sw = jnp.sqrt(w_i)  # (3, Bw)
    a_w = a_i * sw[:, None]
    gamma = jnp.sqrt(sum0(sum0(a_w * a_w)) / n)  # (Ba,)
    gamma = jnp.where(gamma > 0, gamma, 1)
    a_n = a_w / gamma
    nb = math.prod(batch_shape)
    bounds_ok = jnp.broadcast_to(all0(lb_i <= ub_i), (nb,))
    ub_i = jnp.maximum(ub_i, lb_i)  # traced lb > ub: the thruster sits at lb (flagged)
    u = max0(jnp.maximum(jnp.abs(lb_i), jnp.abs(ub_i)))
    u = jnp.where(u > 0, u, 1)
    lo, hi = lb_i / u, ub_i / u

    finite = jnp.broadcast_to(all0(jnp.isfinite(b_i)), (nb,))
    b_i = jnp.broadcast_to(b_i, (3, nb))
    b_safe = jnp.where(finite[None], b_i, 0)
    beta = sw * b_safe / (gamma * u)
    reach = sum0(jnp.sqrt(sum0(a_n * a_n)))  # >= radius of the reachable set
    size = norm0(beta)
    limit = max_demand * reach
    beta = beta * jnp.where(size > limit, limit / jnp.where(size > 0, size, 1), 1)

    # Cold guess; a warm start replaces it as the starting point (not as the
    # centre of the first block) where it scores higher on that block's model.
    cold = jnp.broadcast_to(_pinv_guess(a_n, beta), beta.shape)
    if rest:
        warm = rest[0] * gamma / (u * sw)
        warm = jnp.where(all0(jnp.isfinite(warm))[None], warm, cold)
        warm = jnp.broadcast_to(warm, beta.shape)
        better = proximal_model(a_n, beta, lo, hi, warm, cold, rho) >= proximal_model(a_n, beta, lo, hi, cold, cold, rho)
        lam0 = jnp.where(better[None], warm, cold)
    else:
        lam0 = cold

    kernel = functools.partial(
        dual_newton,
        rho=rho,
        iterations=iterations,
        first=first,
        inner=inner,
        settle_tol=settle_tol,
        searched=searched,
        track=track_iterations,
    )
    lam, z_n, used = chunked(lambda *x: kernel(*x[:5], centre0=x[5]), (a_n, beta, lo, hi, lam0, cold), nb, chunk)
    converged = _certified(a_n, beta, jnp.clip(z_n, lo, hi), lo, hi, tolerance) | ~finite
    converged = converged & bounds_ok
    x = jnp.clip(z_n * u, lb_i, ub_i)  # clip in N: the bounds hold exactly
    # a non-finite demand commands nothing: the least thrust the bounds allow
    x = jnp.where(finite[None], x, jnp.clip(jnp.zeros_like(x), lb_i, ub_i))
    lam = jnp.where(finite[None], lam, 0)
    wrench = sum0(jnp.moveaxis(a_i * x[None], 1, 0))
    residual = b_safe - wrench
    rnorm = norm0(sw * residual)
    one_thruster = gamma * u  # weighted reach of a unit-RMS column at full thrust
    saturated = (rnorm > tolerance * one_thruster) | ~finite
    dual = lam * u * sw / gamma
    out = AllocationResult(
        thrust_n=x,
        wrench=wrench,
        residual=residual,
        residual_norm=jnp.broadcast_to(rnorm, finite.shape),
        saturated=jnp.broadcast_to(saturated, finite.shape),
        finite_demand=finite,
        dual=dual,
        iterations=used,
        converged=converged,
        bounds_ok=bounds_ok,
    )
    return jax.tree_util.tree_map(lambda leaf: from_internal(leaf, batch_shape) if batch_shape else leaf[..., 0], out)


def _certified(a_n, beta, x_n, lo, hi, tolerance):
    """Normalized certificate: the demand is met to ``tolerance`` (one thruster's
    reach is 1 here), or the duality gap of the projection of ``beta`` onto the
    reachable set at ``x_n`` (:func:`formation.allocation.dual_newton.optimality_gap`:
    how far the set reaches beyond ``A x`` towards ``beta``, times ``|r|``) is within
    ``tolerance |r|``. The wrench is then within ``sqrt(tolerance |r|)`` of the
    closest reachable one, and ``x = clip(A' lam)`` is least-norm for its wrench."""
    r = beta - sum0(jnp.moveaxis(a_n * x_n[None], 1, 0))
    rn = norm0(r)
    v = sum0(a_n * r[:, None])
    gap = sum0(jnp.maximum(v, 0) * (hi - x_n) + jnp.maximum(-v, 0) * (x_n - lo))
    return (rn <= tolerance) | (gap <= tolerance * rn)


def _pinv_guess(a_n, beta):
    """``2 (A A')^-1 b``: the pseudo-inverse dual, doubled because about half the
    thrusters of a push-only layout clip to zero (``docs/allocation.md``)."""
    # The six entries summed one by one over the columns: no (6, N, B) buffer.
    h = [sum0(p) for p in gram_products(a_n)]
    eps = jnp.finfo(a_n.dtype).eps
    scale = (h[0] + h[3] + h[5]) * eps
    h = (h[0] + scale, h[1], h[2], h[3] + scale, h[4], h[5] + scale)
    return 2 * jnp.stack(cholesky_solve3(h, (beta[0], beta[1], beta[2])))


def thrust_bounds(thrusters: ThrusterParams) -> tuple[Float[Array, "*batch thrusters"], Float[Array, "*batch thrusters"]]:
    """Thrust bounds from a layout and its faults.

    Args:
        thrusters: the layout (``max_thrust_n``, ``stuck_closed``, ``stuck_open``).

    Returns:
        ``(lb, ub)``, each ``(..., N)`` in N: ``[0, max]`` nominally, ``ub = 0`` when
        stuck closed, ``lb = ub = max`` when stuck open (which wins).
    """
    tmax = thrusters.max_thrust_n
    ub = jnp.where(thrusters.stuck_closed, 0, tmax)
    ub = jnp.where(thrusters.stuck_open, tmax, ub)
    lb = jnp.where(thrusters.stuck_open, tmax, jnp.zeros_like(tmax))
    return lb, ub


def allocate(thrusters: ThrusterParams, wrench_body: Float[ArrayLike, "*batch 3"], **kwargs) -> AllocationResult:
    """Allocate a body-frame wrench demand with a slider's (nominal) thrusters.

    Args:
        thrusters: layout and faults; the nominal geometry
            (:func:`formation.thrusters.nominal_wrench_matrix`) is used, since that
            is what the allocator knows; bounds from :func:`thrust_bounds`.
        wrench_body: ``(..., 3)`` demanded ``(f_x N, f_y N, tau N m)`` in the body frame.
        **kwargs: passed to :func:`solve` (``weights``, ``dual0``, ``iterations``, ...).

    Returns:
        :class:`AllocationResult`.
    """
    lb, ub = thrust_bounds(thrusters)
    return solve(nominal_wrench_matrix(thrusters), wrench_body, lb, ub, **kwargs)


__all__ = [
    "AllocationResult",
    "DEFAULTS",
    "MIN_TORQUE_ARM_M",
    "PAPER_FAST_F64",
    "allocate",
    "default_schedule",
    "default_weights",
    "solve",
    "thrust_bounds",
]
