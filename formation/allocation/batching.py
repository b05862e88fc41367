"""Batch plumbing for :func:`formation.allocation.solve` (no numerics of its own).

Promise: :func:`to_internal` / :func:`from_internal` move a broadcast batch to the
trailing axis and back (the kernel is written structure-of-arrays, batch last);
:func:`chunked` runs a kernel over that axis a cache-sized chunk at a time;
:func:`norm0` is an overflow-safe 2-norm over axis 0 with a finite derivative at 0;
:func:`sum0`, :func:`max0`, :func:`all0` reduce over a (short, static) axis 0 as
elementwise chains.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def to_internal(x, batch_shape, tail):
    """``(*lead, *tail)`` -> ``(*tail, B)`` (or ``(*tail, 1)`` when unbatched)."""
    if x.ndim == len(tail):
        return x[..., None]
    x = jnp.broadcast_to(x, batch_shape + tail).reshape((-1,) + tail)
    return jnp.moveaxis(x, 0, -1)


def from_internal(x, batch_shape):
    """``(*tail, B)`` -> ``(*batch, *tail)``."""
    x = jnp.moveaxis(x, -1, 0)
    return x.reshape(batch_shape + x.shape[1:])


def chunked(kernel, args, nb, chunk):
    """Run ``kernel`` over the trailing batch axis in chunks of ``chunk`` problems.

    A chunk's working set stays in cache; a whole large batch does not (measured:
    about 1.5x faster at 65,536 problems). Arguments whose trailing axis is 1 are
    shared by every chunk. The batch is padded to a whole number of chunks.
    """
    if chunk is None or nb <= chunk:
        return kernel(*args)
    count = -(-nb // chunk)
    pad = count * chunk - nb

    def split(x):
        if x.shape[-1] == 1:
            return None
        x = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, pad)], mode="edge")
        return jnp.moveaxis(x.reshape(x.shape[:-1] + (count, chunk)), -2, 0)

    parts = [split(x) for x in args]
    shared = [x if p is None else None for x, p in zip(args, parts)]

    def one(chunk_args):
        it = iter(chunk_args)
        return kernel(*[x if x is not None else next(it) for x in shared])

    outs = jax.lax.map(one, [p for p in parts if p is not None])
    return tuple(jnp.moveaxis(o, 0, -2).reshape(o.shape[1:-1] + (count * chunk,))[..., :nb] for o in outs)


def _fold0(op, v):
    out = v[0]
    for k in range(1, v.shape[0]):
        out = op(out, v[k])
    return out


# The reductions over the 3 wrench axes or the N thrusters are written as chains of
# elementwise ops, not ``jnp.sum(..., axis=0)``: XLA:CPU (jax 0.10.2) sends a
# reduction over the major axis of a (3, B) or (N, B) array to a library kernel
# ("ynn_fusion") that took 25-40 us per 4,096 problems each, as long as a whole
# Newton step's elementwise fusions (measured, issue 15, third round).
def sum0(v):
    """``jnp.sum(v, axis=0)`` as an unrolled chain of adds (``v.shape[0]`` static, small)."""
    return _fold0(jnp.add, v)


def max0(v):
    """``jnp.max(v, axis=0)`` as an unrolled chain of ``maximum``."""
    return _fold0(jnp.maximum, v)


def all0(v):
    """``jnp.all(v, axis=0)`` as an unrolled chain of ``&``."""
    return _fold0(jnp.logical_and, v)


def norm0(v):
    """2-norm over axis 0, scaled so that huge entries do not overflow and tiny ones
    do not underflow; its derivative at ``v = 0`` is 0, not NaN."""
    big = max0(jnp.abs(v))
    nz = big > 0
    safe = jnp.where(nz, big, 1)
    ssq = sum0((v / safe) ** 2)
    return jnp.where(nz, safe * jnp.sqrt(jnp.where(nz, ssq, 1)), 0)
