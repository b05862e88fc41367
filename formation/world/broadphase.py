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
  False (the contact impulses when no pair is within reach).
* :func:`sweep_contacts` resolves disc contacts with the same impulses as
  :func:`formation.world.contact.disc_contacts_xy` on the pairs a
  sort-and-sweep along X finds: the discs sorted along an axis oblique to the edges, each tested
  against its next ``window`` neighbours in that order (``A x window`` pair
  tests, not ``A^2``). When some disc has more than ``window`` others within
  reach along that axis the window could miss a pair, and the all-pairs form runs
  instead (for the whole batch, by :func:`batch_cond`): exact either way.
  Results agree with the all-pairs form to rounding (the sums run in another
  order).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from formation.world.contact import REACH_MARGIN, any_overlap, disc_contacts_xy, pair_dist2

#: Direction of the sweep axis from X, rad: oblique to the table's edges, so
#: that the rows and columns of a formation do not share one coordinate along
#: it (a pair within reach ``R`` is within ``R`` along any axis, so the
#: choice is free).
SWEEP_AXIS_RAD = 0.4
_UX, _UY = math.cos(SWEEP_AXIS_RAD), math.sin(SWEEP_AXIS_RAD)

#: Partners per disc in the sort-and-sweep (along the sweep axis). With 0.35 m discs, more
#: than 8 discs within 0.35 m along X of one disc means a dense pack; the
#: all-pairs form then runs.
SWEEP_WINDOW = 8
#: Tables up to this many discs use all pairs (measured faster: at 32 discs
#: with pairs in reach the sweep's sort and scatters cost 2.5x all pairs).
SWEEP_MIN_AGENTS = 65


def batch_cond(pred, true_fn, false_fn, state, consts):
    """``true_fn(state, consts)`` if ``pred`` else ``false_fn(state, consts)``,
    one branch per batch under ``vmap`` (module docstring). The functions must
    not close over traced values (pass them in ``consts``)."""
    return _batch_cond(true_fn, false_fn, pred, state, consts)


def _cond(true_fn, false_fn, pred, state, consts):
    return jax.lax.cond(pred, true_fn, false_fn, state, consts)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _batch_cond(true_fn, false_fn, pred, state, consts):
    @jax.custom_batching.custom_vmap
    def gated(pred, state, consts):
        return _cond(true_fn, false_fn, pred, state, consts)

    @gated.def_vmap
    def _rule(axis_size, in_batched, pred, state, consts):
        pred_batched, state_batched, consts_batched = in_batched
        # Unbatched operands stay unbatched (no broadcast copies of shared
        # parameters); every output is batched.
        axes = jax.tree.map(lambda b: 0 if b else None, (state_batched, consts_batched))
        run = jnp.any(pred) if pred_batched else pred
        branches = [jax.vmap(fn, in_axes=axes, axis_size=axis_size) for fn in (true_fn, false_fn)]
        out = jax.lax.cond(run, *branches, state, consts)
        return out, jax.tree.map(lambda _: True, out)

    return gated(pred, state, consts)


@_batch_cond.defjvp
def _batch_cond_jvp(true_fn, false_fn, primals, tangents):
    pred, state, consts = primals
    return jax.jvp(lambda o, c: _cond(true_fn, false_fn, pred, o, c), (state, consts), tangents[1:])


def when_any(pred, fn, state, consts):
    """``fn(state, consts)`` if ``pred``, else ``(state, zeros)`` (``fn``'s
    second output zeroed): ``fn`` must leave a member whose ``pred`` is False
    unchanged, with zeros as its second output. Under ``vmap`` nothing runs
    when no member's predicate holds; when at most
    :func:`compact_capacity` members' do, ``fn`` runs on those members only
    (gathered, then scattered back); else on the whole batch. The same
    result every way (``fn`` is the identity on the others)."""
    return _when_any(fn, pred, state, consts)


def _skip(fn, state, consts):
    extra = jax.eval_shape(fn, state, consts)[1]
    return state, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), extra)


#: Smallest batch whose gated work runs on the members that need it only
#: (:func:`when_any`); below it the gather and scatter cost more than they save.
COMPACT_MIN_BATCH = 64
#: Members gathered at most, as a fraction of the batch (:func:`when_any`).
#: DESIGN: at the bench's crowded 4 x 4 m tables of 4 a pair is within reach
#: in about 1 % of the tables in a substep; 1/16 leaves room for bursts.
COMPACT_FRACTION = 1.0 / 16.0


def compact_capacity(batch: int) -> int:
    """How many members :func:`when_any` gathers at most, in a batch of
    ``batch`` (0: it does not compact)."""
    return 0 if batch < COMPACT_MIN_BATCH else max(1, int(batch * COMPACT_FRACTION))


def _when_any_plain(fn, pred, state, consts):
    return jax.lax.cond(pred, fn, functools.partial(_skip, fn), state, consts)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _when_any(fn, pred, state, consts):
    @jax.custom_batching.custom_vmap
    def gated(pred, state, consts):
        return _when_any_plain(fn, pred, state, consts)

    @gated.def_vmap
    def _rule(axis_size, in_batched, pred, state, consts):
        pred_batched, state_batched, consts_batched = in_batched
        axes = jax.tree.map(lambda b: 0 if b else None, (state_batched, consts_batched))
        whole = jax.vmap(fn, in_axes=axes, axis_size=axis_size)
        skip = functools.partial(_skip, whole)
        spread = lambda v, b: v if b else jnp.broadcast_to(v, (axis_size, *jnp.shape(v)))  # noqa: E731

        def skipped(s, c):
            # Every output batched: the unbatched parts of the state broadcast.
            kept, extra = skip(s, c)
            return jax.tree.map(spread, kept, state_batched), extra

        branches = [skipped, whole]
        cap = compact_capacity(axis_size) if pred_batched else 0
        if not pred_batched:
            index = pred.astype(jnp.int32)
        elif cap == 0:
            index = jnp.any(pred).astype(jnp.int32)
        else:
            count = jnp.sum(pred, dtype=jnp.int32)
            index = jnp.where(count == 0, 0, jnp.where(count <= cap, 2, 1))
            member = jnp.nonzero(pred, size=cap, fill_value=axis_size)[0]

            def compacted(s, c):
                # Padding slots read the last member and are dropped on the way back.
                pick = lambda v, b: v[jnp.minimum(member, axis_size - 1)] if b else v  # noqa: E731
                sub = jax.vmap(fn, in_axes=axes, axis_size=cap)(
                    jax.tree.map(pick, s, state_batched), jax.tree.map(pick, c, consts_batched)
                )
                base = skipped(s, c)
                return jax.tree.map(lambda full, part: full.at[member].set(part, mode="drop"), base, sub)

            branches.append(compacted)
        out = jax.lax.switch(index, branches, state, consts)
        return out, jax.tree.map(lambda _: True, out)

    return gated(pred, state, consts)


@_when_any.defjvp
def _when_any_jvp(fn, primals, tangents):
    pred, state, consts = primals
    return jax.jvp(lambda o, c: _when_any_plain(fn, pred, o, c), (state, consts), tangents[1:])


def _shift(v, o, fill):
    """``v[k + o]`` for every ``k`` (``fill`` past the end)."""
    return jnp.concatenate([v[o:], jnp.full((o,), fill, v.dtype)])


def _unshift(v, o):
    """``v[k - o]`` for every ``k`` (0 before the start)."""
    return jnp.concatenate([jnp.zeros((o,), v.dtype), v[:-o]])


def sweep_pairs(px, py, radius_m, window: int):
    """The sort of the broad phase: ``(order, overflow)``, with ``overflow``
    True when some disc has more than ``window`` others within reach along the
    sweep axis."""
    u = px * _UX + py * _UY
    order = jnp.argsort(u)
    xs = u[order]
    reach = 2.0 * jnp.max(radius_m) * (1.0 + REACH_MARGIN)
    w = min(window, px.shape[0] - 1)
    overflow = jnp.any(xs[w:] - xs[:-w] < reach)
    return order, overflow


def sweep_near(px, py, radius_m, active, order, window: int, group=None):
    """Whether any active pair of the window overlaps (the cheap test); pairs
    of one latch ``group`` do not count."""
    xs, ys, rs, act = px[order], py[order], radius_m[order], active[order]
    gs = jnp.arange(px.shape[0]) if group is None else group[order]
    near = jnp.asarray(False)
    for o in range(1, min(window, px.shape[0] - 1) + 1):
        dx = _shift(xs, o, jnp.inf) - xs
        dy = _shift(ys, o, 0.0) - ys
        reach = (rs + _shift(rs, o, 0.0)) * (1.0 + REACH_MARGIN)
        apart = _shift(gs, o, -1) != gs
        near = near | jnp.any((dx * dx + dy * dy < reach * reach) & act & _shift(act, o, False) & apart)
    return near


def sweep_contacts(xy, consts, *, window: int = SWEEP_WINDOW):
    """One Jacobi pass of disc contacts over the sorted window's pairs.

    Args:
        xy: ``(px, py, vx, vy)``, each ``(A,)``.
        consts: ``(radius_m, inverse_mass_per_kg, restitution, active, group,
            order)`` with ``order`` from :func:`sweep_pairs` (no overflow) and
            ``group`` the ``(A,)`` latch groups (:func:`contacts`).
        window: partners per disc.

    Returns:
        ``((px, py, vx, vy), impulse)`` as :func:`disc_contacts_xy`.
    """
    px, py, vx, vy = xy
    radius, w, restitution, active, group, order = consts
    a = px.shape[0]
    xs, ys, vxs, vys, rs, ws, act, gs = (v[order] for v in (px, py, vx, vy, radius, w, active, group))
    dvx = jnp.zeros_like(xs)
    dvy = jnp.zeros_like(xs)
    dpx = jnp.zeros_like(xs)
    dpy = jnp.zeros_like(xs)
    hit = jnp.zeros((a, a), bool)
    idx = jnp.arange(a)
    for o in range(1, min(window, a - 1) + 1):
        # Pair (k, k + o) in sorted order: k plays i, k + o plays j.
        dx = _shift(xs, o, 0.0) - xs
        dy = _shift(ys, o, 0.0) - ys
        dist2 = dx * dx + dy * dy
        safe = dist2 > 1e-18
        inv = jax.lax.rsqrt(jnp.where(safe, dist2, 1.0))
        dist = dist2 * inv
        # Coincident centres: separate along +X from the lower to the higher index.
        j_idx = _shift(order, o, 0)
        fallback = jnp.sign(j_idx - order).astype(xs.dtype)
        nx = jnp.where(safe, dx * inv, fallback)
        ny = jnp.where(safe, dy * inv, 0.0)
        valid = (idx + o < a) & act & _shift(act, o, False) & (_shift(gs, o, -1) != gs)
        overlap = rs + _shift(rs, o, 0.0) - dist
        wj = _shift(ws, o, 0.0)
        wsum = ws + wj
        touching = valid & (overlap > 0) & (wsum > 0)
        vn = (_shift(vxs, o, 0.0) - vxs) * nx + (_shift(vys, o, 0.0) - vys) * ny
        pair_hit = touching & (vn < 0)
        wsafe = jnp.where(touching, wsum, 1.0)
        j_mag = jnp.where(pair_hit, -(1.0 + restitution) * vn / wsafe, 0.0)
        s_mag = jnp.where(touching, overlap / wsafe, 0.0)
        # -J n on i (sorted k), +J n on j (sorted k + o).
        dvx = dvx - ws * j_mag * nx + _unshift(j_mag * nx, o) * ws
        dvy = dvy - ws * j_mag * ny + _unshift(j_mag * ny, o) * ws
        dpx = dpx - ws * s_mag * nx + _unshift(s_mag * nx, o) * ws
        dpy = dpy - ws * s_mag * ny + _unshift(s_mag * ny, o) * ws
        hit = hit.at[order, j_idx].set(hit[order, j_idx] | pair_hit)
        hit = hit.at[j_idx, order].set(hit[j_idx, order] | pair_hit)
    inverse = jnp.argsort(order)
    out = (xs + dpx, ys + dpy, vxs + dvx, vys + dvy)
    return tuple(v[inverse] for v in out), hit


def contacts(n_passes, xy, consts, *, window: int = SWEEP_WINDOW):
    """``n_passes`` Jacobi passes, all pairs (``A < SWEEP_MIN_AGENTS``) or by
    the sweep; returns ``((px, py, vx, vy), hit (A, A))``. ``consts`` is
    ``(radius_m, inverse_mass, restitution, active[, group])``; ``group``
    ``(A,)`` int (latch groups, ``formation.world.latch``; default every disc
    its own): discs of one group exchange no impulses."""
    radius, w, restitution, active, *rest = consts
    a = xy[0].shape[0]
    group = rest[0] if rest else jnp.arange(a, dtype=jnp.int32)
    consts = (radius, w, restitution, active, group)
    hit = jnp.zeros((a, a), bool)
    for _ in range(n_passes):
        if a < SWEEP_MIN_AGENTS:
            *xy, h = disc_contacts_xy(*xy, radius, w, restitution, active, group)
            xy = tuple(xy)
        else:
            order, overflow = sweep_pairs(xy[0], xy[1], radius, window)
            xy, h = batch_cond(overflow, _all_pairs, functools.partial(sweep_contacts, window=window), xy, (*consts, order))
        hit = hit | h
    return xy, hit


def _all_pairs(xy, consts):
    radius, w, restitution, active, group, _ = consts
    *xy, h = disc_contacts_xy(*xy, radius, w, restitution, active, group)
    return tuple(xy), h


def within_reach_dist2(px, py, radius_m, active, group, *, window: int = SWEEP_WINDOW):
    """:func:`any_within_reach` (pairs of one latch ``group`` excluded) and,
    for tables below ``SWEEP_MIN_AGENTS``, the ``(A, A)`` squared centre
    distances it was decided on (None above: the sweep computes no all-pairs
    distances)."""
    a = px.shape[0]
    if a >= SWEEP_MIN_AGENTS:
        order, overflow = sweep_pairs(px, py, radius_m, window)
        return overflow | sweep_near(px, py, radius_m, active, order, window, group), None
    dist2 = pair_dist2(px, py)
    reach = (radius_m[:, None] + radius_m[None, :]) * (1.0 + REACH_MARGIN)
    upper = np.triu(np.ones((a, a), bool), 1)  # each pair once
    apart = group[:, None] != group[None, :]
    near = jnp.any((dist2 < reach * reach) & upper & apart & active[:, None] & active[None, :])
    return near, dist2


def any_within_reach(px, py, radius_m, active, *, window: int = SWEEP_WINDOW):
    """The cheap test: could any active pair overlap? All pairs for small
    tables, the sorted window (or True on overflow) for large ones."""
    a = px.shape[0]
    if a < SWEEP_MIN_AGENTS:
        return any_overlap(px, py, radius_m, active)
    order, overflow = sweep_pairs(px, py, radius_m, window)
    return overflow | sweep_near(px, py, radius_m, active, order, window)
