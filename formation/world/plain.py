"""The plain substep loop: a control step in which every slider stays lifted
and on the table needs none of the substep's grounding and freezing selects.

Promises:

* :func:`plain_or_masked` ``(ok, bad, plain_fn, masked_fn, operand, consts)``
  is ``masked_fn(operand, consts)``, bit for bit. For one environment, and
  under ``vmap`` over fewer than :data:`PLAIN_MIN_SLIDERS` sliders, it *is*
  that call. Over more, when ``ok`` holds for every environment it runs
  ``plain_fn`` instead and keeps that result unless ``bad(operand, consts, result)`` holds for
  some environment; then it runs ``masked_fn`` after all, from the same
  operand. Derivatives are ``masked_fn``'s (forward and reverse).
* The world step's use (:func:`formation.world.step.step`): ``ok`` says no
  slider is grounded or lost at the step's start, ``bad`` that one is at its
  end, and ``plain_fn`` is the substep loop without the selects that hold a
  grounded slider at rest and freeze a lost one
  (:func:`formation.slider.flight_substep`, ``hold=False``). Grounding and
  loss are monotone within a step (a slider that grounds stays grounded, one
  that is lost stays lost), so a step that starts and ends with neither had
  neither in any substep: every select was the identity, and the plain loop's
  result is the masked loop's, bit for bit (``tests/world/test_world_plain.py``
  checks both paths).

Why (``docs/performance.md``, "The world step"): the selects are the
substep loop's carry written field by field, one pass each; without them
the carry takes the buffered stages' results as they are. Measured at
4,096 x 4, both loops alternated in one process: 1.10x CPU pinned to one
core, 1.08-1.09x wall in two pieces. The cost is a second loop to trace and
compile (about 1 s and 1.5-2.5 s more for that program), so only large
batches have it: the PettingZoo adapter's programs, and a sweep's chunk
below 4,096 sliders (``docking_v1``'s 1,000 runs of 2), are unchanged.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.extend import core as jax_core

from formation.buffered import BUFFER_MIN_SLIDERS
from formation.world.broadphase import with_batch_axis

#: Smallest ``vmap`` batch, in sliders (environments x agents), that compiles
#: the plain loop beside the masked one (:func:`plain_or_masked`). DESIGN: the
#: threshold of the buffered stages (``formation.buffered``), where the
#: measured gain is; below it a program keeps its one loop (and its compile
#: time), so the adapter's programs and a sweep's smaller chunks do not change.
PLAIN_MIN_SLIDERS = BUFFER_MIN_SLIDERS


def plain_or_masked(ok, bad, plain_fn, masked_fn, operand, consts, *, n_sliders: int):
    """``masked_fn(operand, consts)``, computed as ``plain_fn(operand, consts)``
    where that is the same (module docstring).

    Args:
        ok: scalar bool (one environment): ``plain_fn`` may run.
        bad: ``(operand, consts, result) -> scalar bool``: the plain result
            may not be the masked one (True wherever the two could differ).
        plain_fn, masked_fn: ``(operand, consts) -> result``; they must not
            close over traced values (pass them in ``consts``).
        n_sliders: sliders per environment (static): the batch's size in
            sliders decides whether the plain loop is compiled.
    """
    return _plain_or_masked(bad, plain_fn, masked_fn, n_sliders, ok, operand, consts)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2, 3))
def _plain_or_masked(bad, plain_fn, masked_fn, n_sliders, ok, operand, consts):
    @jax.custom_batching.custom_vmap
    def chosen(ok, operand, consts):
        return masked_fn(operand, consts)

    @chosen.def_vmap
    def _rule(axis_size, in_batched, ok, operand, consts):
        _, operand_batched, consts_batched = in_batched
        operand = with_batch_axis(operand, operand_batched, axis_size)
        axes = (jax.tree.map(lambda _: 0, operand_batched), jax.tree.map(lambda b: 0 if b else None, consts_batched))
        masked = jax.vmap(masked_fn, in_axes=axes, axis_size=axis_size)
        if axis_size * n_sliders < PLAIN_MIN_SLIDERS:
            out = masked(operand, consts)
        else:
            # Traced once: the zeros branch takes its shapes from the trace.
            plain_whole = jax.vmap(plain_fn, in_axes=axes, axis_size=axis_size)
            traced, shapes = jax.make_jaxpr(plain_whole, return_shape=True)(operand, consts)
            tree = jax.tree.structure(shapes)

            def plain(o, c):
                return jax.tree.unflatten(tree, jax_core.jaxpr_as_fun(traced)(*jax.tree.leaves((o, c))))

            def zeros(o, c):
                return jax.tree.map(lambda e: jnp.zeros(e.shape, e.dtype), shapes)

            start = jnp.all(ok)
            out = jax.lax.cond(start, plain, zeros, operand, consts)
            redo = ~start | jnp.any(jax.vmap(bad, in_axes=(*axes, 0))(operand, consts, out))

            # The masked loop in one place only (XLA clones a computation
            # for each caller: two callers, two compiles of the loop), in a
            # loop of at most one trip, which updates its carry in place.
            def once(t):
                return jnp.zeros((), bool), masked(operand, consts)

            out = jax.lax.while_loop(lambda t: t[0], once, (redo, out))[1]
        return out, jax.tree.map(lambda _: True, out)

    return chosen(ok, operand, consts)


@_plain_or_masked.defjvp
def _plain_or_masked_jvp(bad, plain_fn, masked_fn, n_sliders, primals, tangents):
    _, operand, consts = primals
    return jax.jvp(masked_fn, (operand, consts), tangents[1:])
