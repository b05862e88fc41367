"""The traced solver as one JAX primitive, batched by calling itself on the batch.

Promises: inside :func:`batched_trace` (which ``formation.rollout``'s batched
sweep program opts into; nothing else does), a traced
``formation.allocation.solve`` is :func:`solve_traced`: what ``solver._solve``
(the batched solver, traced inline) returns for the same arguments, and under ``vmap``
(any depth) what that solver returns for the batched arrays: ``vmap`` adds a
leading batch axis to the arguments and binds the primitive again, which the
solver broadcasts over like any other batch axis. So the solver's program is
traced once, when the enclosing program is lowered, at its whole batch shape,
instead of being traced per problem and then batched equation by equation at
every ``vmap`` level (the docking sweep's trace: about 2 s of CPU of ``vmap``
over runs and agents against 0.3 s for one trace; docs/performance.md, "Monte
Carlo"). Derivatives are those of the inline solver (its ``jvp``).
"""

from __future__ import annotations

import contextlib
import functools
import threading

import jax
import jax.numpy as jnp
import numpy as np
from jax.core import ShapedArray
from jax.interpreters import ad, batching, mlir

from formation.allocation.result import AllocationResult

#: Trailing (per-problem) rank of each argument: a (3, N); b, lb, ub, weights, dual0.
_TAILS = (2, 1, 1, 1, 1, 1)
_NAMES = ("a", "b", "lb", "ub", "weights", "dual0")
_TREE = jax.tree.structure(AllocationResult(*range(10)))


def _flat(args, present, options, solver, *, inline=True):
    """The batched ``solver``'s (``solver._solve``, jitted) result leaves for the
    arguments present: traced inline, or its jitted program when not ``inline``."""
    it = iter(args)
    kw = {name: (next(it) if p else None) for name, p in zip(_NAMES, present)}
    fn = solver.__wrapped__ if inline else solver
    return jax.tree.leaves(fn(kw.pop("a"), kw.pop("b"), kw.pop("lb"), kw.pop("ub"), **kw, **dict(options)))


def _batch_shape(args, present):
    shapes = [np.shape(x)[: max(np.ndim(x) - t, 0)] for x, t in zip(args, [t for t, p in zip(_TAILS, present) if p])]
    return jnp.broadcast_shapes(*shapes)


def _abstract(*avals, present, options, solver):
    """The result's shapes (``AllocationResult``'s leaves) without tracing the solver."""
    a, b = avals[0], avals[1]
    dtype = jnp.result_type(a.dtype, b.dtype)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    # the checks the solver makes when it is traced (same messages)
    if a.ndim < 2 or a.shape[-2] != 3:
        raise ValueError(f"a must have shape (..., 3, N), got {a.shape}")
    if b.shape[-1:] != (3,):
        raise ValueError(f"b must have shape (..., 3), got {b.shape}")
    n = a.shape[-1]
    tails = [(3, n), (3,), (n,), (n,), (3,), (3,)]
    for x, tail in zip(avals, [t for t, p in zip(tails, present) if p]):
        if x.ndim and x.shape[max(x.ndim - len(tail), 0):] != tail[max(len(tail) - x.ndim, 0):]:
            raise ValueError(f"allocation: an argument of shape {x.shape} does not end in {tail}")
    batch = _batch_shape(avals, present)
    f, i, t = dtype, jnp.dtype(jnp.int32), jnp.dtype(bool)
    # thrust_n, wrench, residual, residual_norm, saturated, finite_demand, dual, iterations, converged, bounds_ok
    tails = [((n,), f), ((3,), f), ((3,), f), ((), f), ((), t), ((), t), ((3,), f), ((), i), ((), t), ((), t)]
    return [ShapedArray(batch + tail, dt) for tail, dt in tails]


def _batch_rule(args, dims, *, present, options, solver):
    """``vmap``: the batch axis first, each argument's own batch axes right-aligned
    with the others', then the same primitive on the batched arrays."""
    tails = [t for t, p in zip(_TAILS, present) if p]
    size = next(x.shape[d] for x, d in zip(args, dims) if d is not None)
    n = args[0].shape[-1]
    moved = []
    for x, d, t in zip(args, dims, tails):
        if d is None:  # not mapped
            moved.append((x, False))
            continue
        x = jnp.moveaxis(x, d, 0)
        if x.ndim - 1 < t:  # a scalar bound per problem
            x = jnp.broadcast_to(x[..., None], x.shape + (n,))
        moved.append((x, True))
    inner = max(x.ndim - t - m for (x, m), t in zip(moved, tails))
    out = [x.reshape((size,) + (1,) * (inner + t + 1 - x.ndim) + x.shape[1:]) if m else x for (x, m), t in zip(moved, tails)]
    res = solve_p().bind(*out, present=present, options=options, solver=solver)
    return res, [0] * len(res)


def _jvp_rule(primals, tangents, *, present, options, solver):
    tangents = [ad.instantiate_zeros(t) for t in tangents]
    return jax.jvp(lambda *x: _flat(x, present, options, solver), tuple(primals), tuple(tangents))


@functools.cache
def solve_p():
    """The primitive ``formation_allocation_solve``, made and registered on its
    first use (inside :func:`batched_trace`): ``jax.extend``, which holds the
    ``Primitive`` class, imports Pallas with it (25-40 ms of CPU), which a
    process that never opts in (the PettingZoo env's start) need not pay."""
    from jax.extend.core import Primitive

    p = Primitive("formation_allocation_solve")
    p.multiple_results = True
    p.def_impl(lambda *args, present, options, solver: _flat(args, present, options, solver, inline=False))
    p.def_abstract_eval(_abstract)
    batching.primitive_batchers[p] = _batch_rule
    ad.primitive_jvps[p] = _jvp_rule
    mlir.register_lowering(p, mlir.lower_fun(lambda *args, present, options, solver: _flat(args, present, options, solver), multiple_results=True))
    return p


_STATE = threading.local()


@contextlib.contextmanager
def batched_trace():
    """Within this context, a traced ``solve`` is bound as :func:`solve_p`.

    Only the traces that opt in: the batched program differs from ``vmap`` of
    the per-problem one in how XLA compiles it, so results may differ in the
    last bits (in float32 the fixed budget amplifies that in hard problems:
    jit(vmap(allocate)) of 4,096 random demands, faults and out-of-reach ones
    included, moved 872 rows' thrusts by up to 4.5e-3 N). The docking sweep's
    rows are bit for bit the same either way (docs/performance.md)."""
    depth = getattr(_STATE, "depth", 0)
    _STATE.depth = depth + 1
    try:
        yield
    finally:
        _STATE.depth = depth


def in_batched_trace() -> bool:
    """Whether :func:`batched_trace` is active (in this thread)."""
    return getattr(_STATE, "depth", 0) > 0


def solve_traced(solver, a, b, lb, ub, weights, dual0, options: dict) -> AllocationResult:
    """``solver`` (``formation.allocation.solver._solve``) inside a trace, as
    :func:`solve_p` (the same arguments; ``options`` its keywords)."""
    args = (a, b, lb, ub, weights, dual0)
    present = tuple(x is not None for x in args)
    leaves = solve_p().bind(*[jnp.asarray(x) for x in args if x is not None], present=present,
                          options=tuple(sorted(options.items())), solver=solver)
    return jax.tree.unflatten(_TREE, leaves)
