"""A batched world program flown as equal pieces of its batch, at once, one
thread each, so that one process keeps every core busy.

Promises:

* :func:`in_pieces` ``(fn, pieces=None, in_axes=0)`` returns ``g`` with
  ``g(*args)`` the value of ``fn(*args)``, where ``fn`` is batched along the
  leading axis of every argument whose ``in_axes`` entry is 0 (arguments
  with ``None`` pass whole to every piece) and of every output leaf. ``g``
  cuts those arguments into ``k`` consecutive equal slices, calls ``fn`` on
  each from its own thread at once (``fn`` should be jitted: the pieces share
  its one compiled executable for the piece's shape) and joins the outputs
  along the leading axis.
* ``k`` is the largest divisor of the batch not above ``pieces`` (default
  :func:`default_pieces`: the usable CPUs, at most :data:`MAX_PIECES`); a
  batch that does not split (``k`` = 1) is one plain call ``fn(*args)``.
* Bit for bit ``fn(*args)`` wherever each batch element's result does not
  depend on the batch's size or on the other elements. For
  ``formation.world.step`` under ``vmap`` it can, in the last bits only (the
  same values to float32 rounding: XLA:CPU's fused multiply-adds fall
  differently in two programs): the substep's contact work runs on the
  gathered environments that need it, or on the whole batch when more than
  ``formation.world.broadphase.compact_capacity`` of the batch's do
  (measured: 4,096 x 4, 14 steps, in 2 pieces: 2 values of one table
  differed by 1.5e-8; with every batch gathered, none), and across
  ``formation.buffered.BUFFER_MIN_SLIDERS`` a program's stages are computed
  into buffers or not. Batches below ``formation.world.broadphase.COMPACT_MIN_BATCH``
  tables, cut into pieces on the same side of the buffered threshold, keep
  the bits (``tests/world/test_world_pieces.py``).
* Random keys must come in per batch element (an argument with axis 0):
  a key passed whole and split inside ``fn`` by the batch's size would give
  each piece the first elements' keys.

Why (``docs/performance.md``, "The world step"): one XLA:CPU program of the
batched world runs its thunks one after the other, handed between the
intra-op pool's threads while the other thread spins: on 2 cores, 1.3-1.4x
the CPU time of the same program pinned to one core, for about that one
core's wall rate. Two programs in flight at once keep both threads busy at
the one-core CPU cost (as the sweep's chunks do, ``formation.sweep.backends``).
"""

from __future__ import annotations

import functools
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp

#: Most pieces :func:`default_pieces` gives. Source: measured on 2 cores only
#: (``docs/performance.md``, "The world step"), as the sweep's
#: ``MAX_LOCAL_THREADS``; each piece in flight holds its own buffers.
MAX_PIECES = 4

_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one;
    the sweep's local backend counts its threads by it too)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def default_pieces() -> int:
    """:func:`usable_cpus`, at most :data:`MAX_PIECES`."""
    return min(usable_cpus(), MAX_PIECES)


def split_count(batch: int, pieces: int | None = None) -> int:
    """The pieces a batch of ``batch`` elements is flown in: the largest
    divisor of ``batch`` not above ``pieces`` (default :func:`default_pieces`)."""
    k = max(1, min(int(batch), default_pieces() if pieces is None else int(pieces)))
    while batch % k:
        k -= 1
    return k


def _pool(k: int) -> ThreadPoolExecutor:
    with _POOLS_LOCK:
        if k not in _POOLS:
            _POOLS[k] = ThreadPoolExecutor(k, thread_name_prefix="formation-pieces")
        return _POOLS[k]


@functools.partial(jax.jit, static_argnums=(1,))
def _cut(tree, k: int):
    """``k`` consecutive equal slices of every leaf along axis 0 (one
    program for the whole tree, not one dispatch per leaf)."""

    def cut(x):
        m = x.shape[0] // k
        return [jax.lax.slice_in_dim(x, i * m, (i + 1) * m) for i in range(k)]

    leaves, treedef = jax.tree.flatten(tree)
    cut_leaves = [cut(x) for x in leaves]
    return [jax.tree.unflatten(treedef, [c[i] for c in cut_leaves]) for i in range(k)]


@jax.jit
def _join(outs):
    return jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=0), *outs)


def in_pieces(fn: Callable, pieces: int | None = None, in_axes: int | None | Sequence[int | None] = 0) -> Callable:
    """``fn`` flown as equal pieces of its batch at once, one thread each
    (module docstring). ``in_axes``: 0 or None for every positional argument,
    or one entry per argument."""

    def call(*args):
        axes = (in_axes,) * len(args) if in_axes is None or isinstance(in_axes, int) else tuple(in_axes)
        if len(axes) != len(args) or any(a not in (0, None) for a in axes):
            raise ValueError(f"in_axes {in_axes!r}: expected 0 or None for each of the {len(args)} arguments")
        batched = [a for a, ax in zip(args, axes) if ax == 0]
        sizes = {x.shape[0] for x in jax.tree.leaves(batched)}
        if len(sizes) != 1:
            raise ValueError(f"in_pieces: the batched arguments' leading axes differ or are absent: {sorted(sizes)}")
        k = split_count(sizes.pop(), pieces)
        if k == 1:
            return fn(*args)
        cut = _cut(batched, k)

        def piece(i):
            it = iter(cut[i])
            return jax.block_until_ready(fn(*(next(it) if ax == 0 else a for a, ax in zip(args, axes))))

        return _join(list(_pool(k).map(piece, range(k))))

    return call
