"""A stage of the substep whose results, under a large ``vmap``, are computed
once into buffers of their own instead of re-evaluated by every consumer.

Promises:

* :func:`buffered` ``(fn, index, *args)`` is ``fn(*args)``. Under ``vmap``
  over a batch of at least :data:`BUFFER_MIN_SLIDERS` elements (sliders, all
  environments together), with ``index`` given and unbatched, ``fn`` runs
  inside a conditional on ``index`` whose two branches are both ``fn``: the
  same operations, whose results XLA must then write to the conditional's
  output buffers. The values agree with the plain call's to float32 rounding
  (not bit for bit: XLA:CPU contracts products and sums into fused
  multiply-adds within a fusion, so a new fusion boundary moves the last bit).
* Below the threshold, without ``index``, or without ``vmap``: ``fn(*args)``,
  the same program as before. Derivatives are the plain call's (forward and
  reverse).
* :data:`SEQUENTIAL_BUFFER_BYTES` is XLA:CPU's other buffer rule, the size up
  to which a computation runs on the calling thread (the PettingZoo adapter's
  small programs are laid out to it: ``formation.env.kernels``,
  ``formation.world.step``).

Why (``docs/performance.md``, "The world step"): XLA:CPU emits one loop
fusion per output of the substep's loop body, and each fusion re-evaluates
every operation its output needs. The compensated pose sums, the grounding
and freezing selects, the edges and the contact gate each re-evaluated the
RK4 increments and the air step: the substep loop's fusions held about
1,300 operations where about 300 are distinct.
"""

from __future__ import annotations

import functools
import math

import jax

#: XLA:CPU runs a computation (the program, a loop body, a branch) on the
#: calling thread, thunk after thunk, when every buffer its thunks touch is at
#: most this many bytes (the thunk executor's fixed
#: ``execute_sequential_buffer_threshold``); above it, ready thunks go to its
#: thread pool, whose hand-offs and spinning workers cost more than tiny
#: kernels (``docs/performance.md``, "The PettingZoo step").
SEQUENTIAL_BUFFER_BYTES = 512

#: Smallest ``vmap`` batch (elements of the largest batched operand) whose
#: stages run into buffers of their own (:func:`buffered`). DESIGN: measured
#: in CPU time, one process, alternated (``docs/performance.md``, "The world
#: step"): the world at 4,096 x 4 1.17-1.2x for the air step and RK4, and
#: 1.07-1.12x more for the new pressure; 256 x 4 1.09-1.17x. Set at the
#: nozzle gate's ``formation.nozzle.GATE_MIN_SLIDERS``, not lower: a sweep's
#: rows are bit for bit the same at every chunk size where they were measured
#: (``docs/sweeps.md``: ``docking_v1`` at 125 to 1,000 runs of 2 sliders),
#: and batches below both thresholds keep the plain program and its bits.
BUFFER_MIN_SLIDERS = 4096


def buffered(fn, index, *args):
    """``fn(*args)``, its results in buffers of their own under a large
    ``vmap`` (module docstring). ``fn`` must not close over traced values;
    ``index`` is the substep's unbatched int32 index in its loop, or None."""
    if index is None:
        return fn(*args)
    return _buffered(fn, index, *args)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _buffered(fn, index, *args):
    @jax.custom_batching.custom_vmap
    def staged(index, *args):
        return fn(*args)

    @staged.def_vmap
    def _rule(axis_size, in_batched, index, *args):
        index_batched, args_batched = in_batched[0], in_batched[1:]
        axes = jax.tree.map(lambda b: 0 if b else None, args_batched)
        whole = jax.vmap(fn, in_axes=axes, axis_size=axis_size)
        batched = [v for v, b in zip(jax.tree.leaves(args), jax.tree.leaves(args_batched)) if b]
        size = max((math.prod(v.shape) for v in batched), default=0)
        if index_batched or size < BUFFER_MIN_SLIDERS:
            out = whole(*args)
        else:
            # Both branches are fn: which one runs does not matter, only that
            # XLA cannot fold the choice (the index is a loop's counter).
            out = jax.lax.cond(index % 2 == 0, whole, whole, *args)
        return out, jax.tree.map(lambda _: True, out)

    return staged(index, *args)


@_buffered.defjvp
def _buffered_jvp(fn, primals, tangents):
    return jax.jvp(fn, primals[1:], tangents[1:])
