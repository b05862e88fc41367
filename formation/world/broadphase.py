"""Contacts that scale: branches that stay branches under ``vmap``, and a
sort-and-sweep broad phase.

Promises:

* :func:`batch_cond` is ``lax.cond`` for one environment; under ``vmap`` it
  runs one branch for the *whole batch*: ``true_fn`` if any member's predicate
  holds, else ``false_fn`` (a plain ``lax.cond`` with a batched predicate
  would run both for everyone). So both branches must be right for a member
  whose predicate is False. Differentiable forward and reverse (derivatives go
  through the plain ``lax.cond``).
* :func:`when_any` skips work that is a no-op for members whose predicate is
  False (the contact impulses when no pair is within reach); under a large
  ``vmap`` it runs on the members that need it only, or (``compact=False``,
  the docking weld's gate) on the whole batch when any member does.
* :func:`with_batch_axis`: a ``custom_vmap`` rule's operands with the batch
  axis in front (the unbatched ones broadcast), as these rules and
  :mod:`formation.world.valves`' drive take them.
* :func:`gate` and :func:`contact_branch` are a substep's contact gate and
  contact work (touches, events, impulses): all pairs as ``(A, A)`` arrays
  below ``BROAD_MIN_AGENTS`` discs, from it on the cells broad phase
  (:mod:`formation.world.cells`), which falls back to all pairs (for the
  batch, by :func:`batch_cond`) whenever its band or pair list could miss a
  pair: the same contacts either way, the impulse sums to rounding.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from formation.world import cells
from formation.world.contact import REACH_MARGIN, any_overlap, disc_contacts_xy, pair_dist2, touches

#: Tables from this many discs use the cells broad phase
#: (:mod:`formation.world.cells`); smaller ones all pairs. Measured
#: (``docs/performance.md``, "Scaling with agents per table", CPU time, in
#: one process): all pairs 13 % faster at 32 discs apart (even in reach),
#: the cells 10 % faster at 64 apart (40 % in reach), 1.7x at 128 and 2.4x at
#: 256. Kept at 65, not lowered to the crossover: below it the gate's
#: all-pairs distances give every pair's closest approach each substep
#: (``docs/world.md``), a record that would otherwise be sampled per step.
BROAD_MIN_AGENTS = 65
#: The name ``formation.world.substeps`` and ``step`` use: below it the gate
#: gives all-pairs distances.
SWEEP_MIN_AGENTS = BROAD_MIN_AGENTS


def batch_cond(pred, true_fn, false_fn, state, consts):
    """``true_fn(state, consts)`` if ``pred`` else ``false_fn(state, consts)``,
    one branch per batch under ``vmap`` (module docstring). The functions must
    not close over traced values (pass them in ``consts``)."""
    return _batch_cond(true_fn, false_fn, pred, state, consts)


def _cond(true_fn, false_fn, pred, state, consts):
    return jax.lax.cond(pred, true_fn, false_fn, state, consts)


def with_batch_axis(tree, is_batched, axis_size: int):
    """Every leaf of ``tree`` with the batch axis in front, for a
    ``custom_vmap`` rule: as it is where ``is_batched`` (the rule's matching
    tree of bools) says so, else broadcast to ``axis_size`` rows."""
    return jax.tree.map(lambda v, b: v if b else jnp.broadcast_to(v, (axis_size, *jnp.shape(v))), tree, is_batched)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _batch_cond(true_fn, false_fn, pred, state, consts):
    @jax.custom_batching.custom_vmap
    def gated(pred, state, consts):
        return _cond(true_fn, false_fn, pred, state, consts)

    @gated.def_vmap
    def _rule(axis_size, in_batched, pred, state, consts):
        pred_batched, state_batched, consts_batched = in_batched
        # Unbatched constants stay unbatched (no broadcast copies of shared
        # parameters); every output is batched, so the state goes in batched
        # (its unbatched leaves broadcast): a loop over it inside a branch
        # then batches its body once, not again for each carry that turns
        # batched (the trace of a batched world step: DESIGN, a cost of the
        # sweep's warm start).
        state = with_batch_axis(state, state_batched, axis_size)
        axes = (jax.tree.map(lambda _: 0, state_batched), jax.tree.map(lambda b: 0 if b else None, consts_batched))
        run = jnp.any(pred) if pred_batched else pred
        branches = [jax.vmap(fn, in_axes=axes, axis_size=axis_size) for fn in (true_fn, false_fn)]
        out = jax.lax.cond(run, *branches, state, consts)
        return out, jax.tree.map(lambda _: True, out)

    return gated(pred, state, consts)


@_batch_cond.defjvp
def _batch_cond_jvp(true_fn, false_fn, primals, tangents):
    pred, state, consts = primals
    return jax.jvp(lambda o, c: _cond(true_fn, false_fn, pred, o, c), (state, consts), tangents[1:])


def when_any(pred, fn, state, consts, compact: bool = True):
    """``fn(state, consts)`` if ``pred``, else ``(state, zeros)`` (``fn``'s
    second output zeroed): ``fn`` must leave a member whose ``pred`` is False
    unchanged, with zeros as its second output. Under ``vmap`` nothing runs
    when no member's predicate holds; when at most
    :func:`compact_capacity` members' do, ``fn`` runs on those members only
    (gathered, then scattered back); else on the whole batch. The same
    result every way (``fn`` is the identity on the others).

    ``compact=False`` (a predicate that rarely holds and is the same for
    every substep of a loop, such as the docking weld's): no gathering; under
    ``vmap`` of a large batch ``fn`` runs on the whole batch, inside a loop
    of at most one trip, when any member's predicate holds. Why: the
    compaction's counting, gather and scatter ran every substep whether or
    not a member needed it, about 20 small thunks (``docs/performance.md``,
    "The world step": 1.01-1.02x of a 4,096 x 4 world step in two pieces,
    none on one core), and a loop updates its carry in place where a
    conditional that passes the state through copies it."""
    return _when_any(fn, compact, pred, state, consts)


def _skip(fn, state, consts):
    extra = jax.eval_shape(fn, state, consts)[1]
    return state, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), extra)


#: Smallest batch whose gated work runs on the members that need it only
#: (:func:`when_any`); below it the gather and scatter cost more than they save.
COMPACT_MIN_BATCH = 64
#: Members gathered at most, as a fraction of the batch (:func:`when_any`),
#: and at least :data:`COMPACT_MIN_MEMBERS`. DESIGN: the gathered work is
#: done for every slot, used or not, so the capacity is its cost; above it
#: the whole batch runs. Counted on the bench's crowded 4 x 4 m tables of 4
#: (4,096 tables, steps 3-16): 4-33 tables a substep have a pair within
#: reach or touching, 16-20 on average (0.5 %, at most 0.8 %). At 1/16 the
#: 256 gathered tables' contact work was about 60 % of the gate's; measured in
#: one process, alternated, pinned to one core (``docs/performance.md``,
#: "Tenth round"): 1/64 ran the 4,096 x 4 rollout 1.06-1.07x, and 1.08x in
#: two pieces of 2,048 (a capacity of 32), 1/128 no faster (bursts above
#: 32 then run the whole batch); at 256 tables a capacity of 4 ran 0.975x
#: (bursts), 8 1.015x.
COMPACT_FRACTION = 1.0 / 64.0
COMPACT_MIN_MEMBERS = 8


def compact_capacity(batch: int) -> int:
    """How many members :func:`when_any` gathers at most, in a batch of
    ``batch`` (0: it does not compact)."""
    if batch < COMPACT_MIN_BATCH:
        return 0
    return max(COMPACT_MIN_MEMBERS, int(batch * COMPACT_FRACTION))


def _when_any_plain(fn, pred, state, consts):
    return jax.lax.cond(pred, fn, functools.partial(_skip, fn), state, consts)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _when_any(fn, compact, pred, state, consts):
    @jax.custom_batching.custom_vmap
    def gated(pred, state, consts):
        return _when_any_plain(fn, pred, state, consts)

    @gated.def_vmap
    def _rule(axis_size, in_batched, pred, state, consts):
        pred_batched, state_batched, consts_batched = in_batched
        axes = jax.tree.map(lambda b: 0 if b else None, (state_batched, consts_batched))
        cap = compact_capacity(axis_size) if pred_batched else 0
        if cap and not compact:
            out = _whole_once(fn, axes, axis_size, jnp.any(pred), state, consts, state_batched)
            return out, jax.tree.map(lambda _: True, out)
        if cap:
            count = jnp.sum(pred, dtype=jnp.int32)
            member = jnp.nonzero(pred, size=cap, fill_value=axis_size)[0]
            out = _gathered_then_whole(fn, axes, axis_size, cap, count, member, state, consts, in_batched)
            return out, jax.tree.map(lambda _: True, out)
        whole = jax.vmap(fn, in_axes=axes, axis_size=axis_size)
        skip = functools.partial(_skip, whole)

        def skipped(s, c):
            # Every output batched: the unbatched parts of the state broadcast.
            kept, extra = skip(s, c)
            return with_batch_axis(kept, state_batched, axis_size), extra

        index = (jnp.any(pred) if pred_batched else pred).astype(jnp.int32)
        out = jax.lax.switch(index, [skipped, whole], state, consts)
        return out, jax.tree.map(lambda _: True, out)

    return gated(pred, state, consts)


def _gathered_then_whole(fn, axes, axis_size, cap, count, member, state, consts, in_batched):
    """:func:`when_any` on a batch of ``axis_size`` with ``count`` members
    (the first ``cap`` indices ``member``, padded with ``axis_size``): a
    conditional whose outputs are the ``cap`` gathered members' results only
    (zeros when ``count`` is 0 or above ``cap``), scattered back outside it
    (every index dropped then); then, above ``cap``, the whole batch, in a
    loop of at most one trip (a loop updates its carry in place). Why: a
    conditional's outputs are buffers of their own, so a branch that passes
    the state through copies all of it every time it is taken
    (``docs/performance.md``, "The world step"). The same results as
    gathering inside the branch: the same ``fn`` on the same rows."""
    _, state_batched, consts_batched = in_batched
    full = with_batch_axis(state, state_batched, axis_size)
    few = (count > 0) & (count <= cap)
    safe = jnp.minimum(member, axis_size - 1)

    def rows(s, c):
        # Padding slots read the last member and are dropped on the way back.
        pick = lambda v, b: v[safe] if b else v  # noqa: E731
        return jax.vmap(fn, in_axes=axes, axis_size=cap)(
            jax.tree.map(pick, s, state_batched), jax.tree.map(pick, c, consts_batched)
        )

    # The gathered rows' shapes, traced once: every output of the vmapped fn
    # has the batch axis in front, so the whole batch's extra outputs are the
    # same shapes with axis_size rows.
    shapes = jax.eval_shape(rows, state, consts)
    zeros = lambda e, n: jnp.zeros((n, *e.shape[1:]), e.dtype)  # noqa: E731
    extra = jax.tree.map(lambda e: zeros(e, axis_size), shapes[1])
    sub = jax.lax.cond(few, rows, lambda s, c: jax.tree.map(lambda e: zeros(e, cap), shapes), state, consts)
    where = jnp.where(few, member, axis_size)
    out = jax.tree.map(lambda f, part: f.at[where].set(part, mode="drop"), (full, extra), sub)
    return _whole_if(fn, axes, axis_size, count > cap, out, consts, state_batched)


def _whole(fn, axes, axis_size, state_batched):
    """``fn`` vmapped over the whole batch of its state (every leaf batched,
    :func:`with_batch_axis`), its constants as ``axes`` has them."""
    return jax.vmap(fn, in_axes=(jax.tree.map(lambda _: 0, state_batched), axes[1]), axis_size=axis_size)


def _whole_if(fn, axes, axis_size, run, out, consts, state_batched):
    """``out`` (the batched ``(state, extra)``), or ``fn`` vmapped over the
    whole batch of its state if ``run``: a loop of at most one trip, which
    updates its carry in place."""
    whole = _whole(fn, axes, axis_size, state_batched)

    def once(t):
        _, (s, _) = t
        return jnp.zeros((), bool), whole(s, consts)

    return jax.lax.while_loop(lambda t: t[0], once, (run, out))[1]


def _whole_once(fn, axes, axis_size, run, state, consts, state_batched):
    """``fn`` vmapped over the whole batch if ``run``, else the state and
    zeros (:func:`when_any`, ``compact=False``)."""
    full = with_batch_axis(state, state_batched, axis_size)
    shapes = jax.eval_shape(_whole(fn, axes, axis_size, state_batched), full, consts)[1]
    extra = jax.tree.map(lambda e: jnp.zeros(e.shape, e.dtype), shapes)
    return _whole_if(fn, axes, axis_size, run, (full, extra), consts, state_batched)


@_when_any.defjvp
def _when_any_jvp(fn, compact, primals, tangents):
    pred, state, consts = primals
    return jax.jvp(lambda o, c: _when_any_plain(fn, pred, o, c), (state, consts), tangents[1:])


def contacts(n_passes, xy, consts):
    """``n_passes`` Jacobi passes, all pairs (``A < BROAD_MIN_AGENTS``) or on
    the cells' pairs; returns ``((px, py, vx, vy), hit (A, A))``. ``consts``
    is ``(radius_m, inverse_mass, restitution, active[, group])``; ``group``
    ``(A,)`` int (latch groups, ``formation.world.latch``; default every disc
    its own): discs of one group exchange no impulses."""
    radius, w, restitution, active, *rest = consts
    a = xy[0].shape[0]
    group = rest[0] if rest else jnp.arange(a, dtype=jnp.int32)
    consts = (radius, w, restitution, active, group)
    hit = jnp.zeros((a, a), bool)
    for _ in range(n_passes):
        if a >= BROAD_MIN_AGENTS:
            # Sorted again each pass: the corrections move the discs.
            pairs = cells.pairs_of(_band(xy[0], xy[1], radius, active, group)[0], cells.pair_capacity(a))
            xy, h = batch_cond(pairs.overflow, _all_pairs, _cell_pass, xy, (*consts, pairs))
        else:
            *xy, h = disc_contacts_xy(*xy, radius, w, restitution, active, group)
            xy = tuple(xy)
        hit = hit | h
    return xy, hit


def _all_pairs(xy, consts):
    radius, w, restitution, active, group, _ = consts
    *xy, h = disc_contacts_xy(*xy, radius, w, restitution, active, group)
    return tuple(xy), h


def _band(px, py, radius, active, group):
    cell = cells.cell_size_m(radius)
    return cells.band_of(px, py, radius, active, group, cell, cells.band_width(px.shape[0]), REACH_MARGIN)


def _cell_pass(xy, consts):
    radius, w, restitution, active, group, pairs = consts
    xy, hit = cells.pair_contacts(xy, radius, w, restitution, active, group, pairs)
    return xy, cells.hit_matrix(hit, pairs, xy[0].shape[0])


def gate(px, py, radius_m, active, group):
    """The contact gate of a substep: ``(near, dist2, band)``: whether some
    active pair of different latch ``group`` could overlap (conservative by
    ``REACH_MARGIN``; True on a broad-phase overflow); below
    ``BROAD_MIN_AGENTS`` the ``(A, A)`` squared centre distances it was
    decided on, and None for ``band``; from it on None for ``dist2`` and the
    cells' sorted band (:func:`formation.world.cells.band_of`), to hand to
    :func:`contact_branch` as a sixth const."""
    a = px.shape[0]
    if a >= BROAD_MIN_AGENTS:
        band, near = _band(px, py, radius_m, active, group)
        return near, None, band
    dist2 = pair_dist2(px, py)
    reach = (radius_m[:, None] + radius_m[None, :]) * (1.0 + REACH_MARGIN)
    upper = np.triu(np.ones((a, a), bool), 1)  # each pair once
    apart = group[:, None] != group[None, :]
    near = jnp.any((dist2 < reach * reach) & upper & apart & active[:, None] & active[None, :])
    return near, dist2, None


def within_reach_dist2(px, py, radius_m, active, group):
    """:func:`gate` without the band: ``(near, dist2)``."""
    return gate(px, py, radius_m, active, group)[:2]


def any_within_reach(px, py, radius_m, active):
    """The cheap test: could any active pair overlap? All pairs for small
    tables, the cells' band (or True on overflow) for large ones."""
    a = px.shape[0]
    if a < BROAD_MIN_AGENTS:
        return any_overlap(px, py, radius_m, active)
    return gate(px, py, radius_m, active, jnp.arange(a))[0]


def contact_branch(n_passes, state, consts):
    """The contact work of a substep (``formation.world.substeps`` gates it
    with :func:`when_any`): touches (events and approach speeds, on the state
    before the impulses, :func:`formation.world.contact.touches`), then
    ``n_passes`` Jacobi passes of impulses. ``state`` is ``(x, y, vx, vy,
    contact, n_contact, touching, pair_events, impact)``, ``consts``
    ``(radius_m, inverse_mass, restitution, active, group[, band])`` (the
    band from :func:`gate`, else sorted here); returns ``(state, False)``.
    All pairs below ``BROAD_MIN_AGENTS`` discs; from it on, touches and
    impulses on the cells' pair list, or all pairs, for the batch, when the
    band or the list overflows: the same records either way (the impulse
    sums to rounding)."""
    a = state[0].shape[0]
    radius, _, _, active, group, *band = consts
    consts = consts[:5]
    if a < BROAD_MIN_AGENTS:
        return _dense_all_pairs(n_passes, state, (consts, None)), jnp.zeros((), bool)
    band = band[0] if band else _band(state[0], state[1], radius, active, group)[0]
    pairs = cells.pairs_of(band, cells.pair_capacity(a))
    branch = functools.partial(_cells_branch, n_passes)
    dense = functools.partial(_dense_all_pairs, n_passes)
    return batch_cond(pairs.overflow, dense, branch, state, (consts, pairs)), jnp.zeros((), bool)


def _record(state, xy, hit, touch):
    contact, n_contact = state[4] | hit, state[5] + jnp.sum(hit, axis=1, dtype=jnp.int32)
    return (*xy, contact, n_contact, *touch)


def _dense_all_pairs(n_passes, state, c):
    """All pairs: the ``(A, A)`` touches, then ``n_passes`` passes."""
    consts, _ = c
    x, y, vx, vy, _, _, touching, pair_events, impact = state
    radius, _, _, active, group = consts
    pair_ok = active[:, None] & active[None, :] & (group[:, None] != group[None, :])
    touching, began, approach = touches(x, y, vx, vy, radius, pair_ok, touching)
    touch = (touching, pair_events + began.astype(jnp.int32), jnp.where(began, jnp.maximum(impact, approach), impact))
    xy, hit = (x, y, vx, vy), jnp.zeros((x.shape[0],) * 2, bool)
    for _ in range(n_passes):
        *xy, h = disc_contacts_xy(*xy, *consts)
        xy, hit = tuple(xy), hit | h
    return _record(state, xy, hit, touch)


def _cells_branch(n_passes, state, c):
    consts, pairs = c
    x, y, vx, vy, contact, n_contact, touching, pair_events, impact = state
    radius, w, restitution, active, group = consts
    xy = (x, y, vx, vy)
    touch = cells.pair_touches(xy, radius, active, group, touching, pair_events, impact, pairs)
    xy, hit = cells.pair_contacts(xy, radius, w, restitution, active, group, pairs)
    if n_passes == 1:  # each pair listed once: count straight from the list
        contact, n_contact = cells.record_hits(contact, n_contact, hit, pairs)
        return (*xy, contact, n_contact, *touch)
    more, hits = contacts(n_passes - 1, xy, consts)
    return _record(state, more, hits | cells.hit_matrix(hit, pairs, x.shape[0]), touch)
