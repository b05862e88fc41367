"""The cells broad phase finds the same pairs and resolves the same contacts
as all pairs (per substep, over rollouts, through the overflow fallback,
under vmap and grad), and the batch-level branches are exact under vmap and
differentiable."""

import functools

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from formation.world import broadphase, cells, default_world_params, initial_world_state, step  # noqa: E402
from formation.world.contact import disc_contacts_xy  # noqa: E402

AGREE_ATOL = 1e-12  # m, m/s: the same impulses summed in another order
#: float32 rollouts: the sums' order moves the last bits, and the bounces
#: that follow amplify them over the steps compared.
AGREE_F32_ATOL = 1e-4
A = 80  # at least broadphase.BROAD_MIN_AGENTS


def _table(seed, size_m, a=A, dtype=jnp.float64):
    rng = np.random.default_rng(seed)
    px, py = rng.uniform(0.2, size_m - 0.2, (2, a))
    # A few pairs placed close, as contacts on a real table.
    px[1:20:2], py[1:20:2] = px[0:20:2] + rng.uniform(-0.3, 0.3, 10), py[0:20:2] + rng.uniform(-0.3, 0.3, 10)
    vx, vy = rng.normal(0, 0.5, (2, a))
    radius = np.full(a, 0.175)
    radius[::7] = 0.2  # mixed radii
    w = 1.0 / rng.uniform(3.0, 6.0, a)
    w[:3] = 0.0  # three grounded discs
    active = np.ones(a, bool)
    active[3] = False  # one lost
    group = np.arange(a)
    group[5] = 4  # one latched pair
    xy = tuple(jnp.asarray(v, dtype) for v in (px, py, vx, vy))
    consts = (jnp.asarray(radius, dtype), jnp.asarray(w, dtype), jnp.asarray(0.5, dtype), jnp.asarray(active), jnp.asarray(group, jnp.int32))
    return xy, consts


BAND = jax.jit(broadphase._band)
PAIRS = jax.jit(lambda b: cells.pairs_of(b, cells.pair_capacity(A)))


@pytest.mark.parametrize("size_m", [14.0, 9.0], ids=["sparse", "crowded"])
def test_cells_list_every_pair_within_reach_once(size_m):
    """Against brute force: the listed pairs are exactly the active pairs of
    different groups closer than the cell size, each once; the gate is the
    all-pairs gate. A row of 20 discs 0.36 m apart on the table's X axis
    (a formation's line) in every other table."""
    for seed in range(6):
        xy, (radius, _, _, active, group) = _table(seed, size_m)
        if seed % 2:
            xy = (xy[0].at[20:40].set(1.0 + 0.36 * np.arange(20)), xy[1].at[20:40].set(2.0), *xy[2:])
        band, near = BAND(xy[0], xy[1], radius, active, group)
        pairs = PAIRS(band)
        assert not bool(pairs.overflow)
        x, y, r, act, g = (np.asarray(v) for v in (xy[0], xy[1], radius, active, group))
        d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
        ok = np.triu(act[:, None] & act[None, :] & (g[:, None] != g[None, :]), 1)
        want = {(i, j) for i, j in zip(*np.nonzero(ok & (d < float(cells.cell_size_m(radius)))))}
        got = [tuple(sorted(p)) for p, v in zip(zip(np.asarray(pairs.i), np.asarray(pairs.j)), np.asarray(pairs.valid)) if v]
        assert len(got) == len(set(got)) and set(got) == want
        reach = (r[:, None] + r[None, :]) * (1.0 + broadphase.REACH_MARGIN)
        assert bool(near) == bool(np.any(ok & (d < reach)))


def _records(a, seed):
    rng = np.random.default_rng(seed)
    touching = rng.uniform(size=(a, a)) < 0.3
    return (
        jnp.asarray(rng.uniform(size=(a, a)) < 0.1),
        jnp.asarray(rng.integers(0, 3, a), jnp.int32),
        jnp.asarray(touching | touching.T),
        jnp.asarray(rng.integers(0, 2, (a, a)), jnp.int32),
        jnp.asarray(rng.uniform(0, 0.2, (a, a))),
    )


BRANCH = jax.jit(broadphase.contact_branch, static_argnums=0)
ALL_PAIRS = jax.jit(lambda n, s, c: broadphase._dense_all_pairs(n, s, (c, None)), static_argnums=0)


@pytest.mark.parametrize("size_m", [14.0, 3.0], ids=["cells", "overflow"])
def test_contact_branch_matches_all_pairs(size_m):
    """Touch records and one Jacobi pass on the cells' pairs, or (80 discs
    on 9 m^2: overflow) all pairs: the same records bit for bit, the same
    positions and velocities to rounding."""
    for seed in range(3):
        xy, consts = _table(seed, size_m)
        state = (*xy, *_records(A, seed))
        band, _ = BAND(xy[0], xy[1], consts[0], consts[3], consts[4])
        assert bool(PAIRS(band).overflow) == (size_m == 3.0)
        got, _ = BRANCH(1, state, (*consts, band))
        want = ALL_PAIRS(1, state, consts)
        np.testing.assert_allclose(np.stack(got[:4]), np.stack(want[:4]), atol=AGREE_ATOL)
        for g, w in zip(got[4:], want[4:]):
            np.testing.assert_array_equal(g, w)
        assert int(jnp.sum(got[5])) > int(jnp.sum(state[5]))  # impulses were resolved


def test_contacts_passes_and_grad_match_all_pairs():
    """Two passes (the second sorts again), vmapped over two tables, and the
    derivative of the result by the velocities: as all pairs."""
    tables = [_table(seed, 14.0) for seed in (0, 1)]
    xy = tuple(jnp.stack(v) for v in zip(*(t[0] for t in tables)))
    consts = tables[0][1]

    def cells_fn(xy):
        return broadphase.contacts(2, xy, consts)[0]

    def all_fn(xy):
        out = xy
        for _ in range(2):
            out = tuple(disc_contacts_xy(*out, *consts)[:4])
        return out

    got = jax.jit(jax.vmap(cells_fn))(xy)
    want = jax.jit(jax.vmap(all_fn))(xy)
    np.testing.assert_allclose(np.stack(got), np.stack(want), atol=AGREE_ATOL)

    def loss(fn):
        return lambda xy: jnp.sum(jnp.stack(fn(xy)) ** 2)

    g_cells = jax.jit(jax.vmap(jax.grad(loss(cells_fn))))(xy)
    g_all = jax.jit(jax.vmap(jax.grad(loss(all_fn))))(xy)
    np.testing.assert_allclose(np.stack(g_cells), np.stack(g_all), atol=1e-10)
    assert np.any(np.abs(np.stack(g_cells)[:2] - 2 * np.stack(got)[:2]) > 1e-6)  # the positions move the velocities


def test_batch_cond_is_exact_under_vmap_and_differentiable():
    def true_fn(x, c):
        return x * c, jnp.ones((), bool)

    def false_fn(x, c):
        return x, jnp.zeros((), bool)

    def f(x, c):
        return broadphase.batch_cond(x[0] > 0, true_fn, false_fn, x, c)

    x = jnp.array([[1.0, 2.0], [-1.0, 3.0]])
    c = jnp.array([2.0, 2.0])
    out, flag = jax.vmap(f)(x, c)
    # The batch ran true_fn (one member needs it); false_fn members would not
    # be unchanged here, which is why callers must pass branches that agree.
    np.testing.assert_allclose(out, x * 2.0)
    np.testing.assert_array_equal(flag, [True, True])
    grad = jax.vmap(jax.grad(lambda x, c: jnp.sum(f(x, c)[0])))(x, c)
    np.testing.assert_allclose(grad, [[2.0, 2.0], [1.0, 1.0]])


@pytest.mark.parametrize("size_m", [12.0, 2.0], ids=["cells", "packed"])
def test_latch_groups_exchange_no_impulses_in_the_cells(size_m):
    # Every disc latched to its neighbour in index order (pairs 2k, 2k+1 one
    # group): the cells and all pairs agree with the groups, and no pair of
    # one group is hit.
    xy, consts = _table(1, size_m)
    consts = consts[:4]
    group = jnp.asarray(np.arange(A) // 2, jnp.int32)
    want = disc_contacts_xy(*xy, *consts, group)
    got_xy, got_hit = jax.jit(broadphase.contacts, static_argnums=0)(1, xy, (*consts, group))
    np.testing.assert_allclose(np.stack(got_xy), np.stack(want[:4]), atol=AGREE_ATOL)
    np.testing.assert_array_equal(got_hit, want[4])
    same = np.asarray(group)[:, None] == np.asarray(group)[None, :]
    assert not np.asarray(got_hit)[same].any()
    free = disc_contacts_xy(*xy, *consts)[4]
    assert np.asarray(free)[same & ~np.eye(A, dtype=bool)].any() or size_m == 12.0  # packed: groups did touch


def _gated_double(x, c, compact=True):
    """``when_any`` on ``x[0] > 0``: scales ``x`` by ``c`` and flags it (the
    identity with a False flag where ``x[0] <= 0``, as ``when_any`` asks)."""

    def fn(x, c):
        return jnp.where(x[0] > 0, x * c, x), x[0] > 0

    return broadphase.when_any(x[0] > 0, fn, x, c, compact=compact)


#: Compacted (gathered members), and the whole batch in a one-trip loop
#: (``compact=False``, the docking weld's gate).
GATED = {
    compact: jax.jit(jax.vmap(functools.partial(_gated_double, compact=compact))) for compact in (True, False)
}
BATCH = 2 * broadphase.COMPACT_MIN_BATCH  # compacted: capacity 8 of 128


@pytest.mark.parametrize("compact", [True, False], ids=["compact", "whole"])
@pytest.mark.parametrize("n_members", [0, 3, broadphase.compact_capacity(BATCH), BATCH // 2, BATCH])
def test_when_any_runs_on_its_members_only_at_every_count(n_members, compact):
    """None, a few (gathered and scattered back), exactly the capacity, and
    more than it (the whole batch): each member scaled, every other member
    unchanged with a False flag, in any order of members; with or without
    the compaction."""
    rng = np.random.default_rng(n_members)
    x = rng.uniform(0.5, 1.5, (BATCH, 3))
    member = np.zeros(BATCH, bool)
    member[rng.choice(BATCH, n_members, replace=False)] = True
    x[~member, 0] *= -1.0
    out, flag = GATED[compact](jnp.asarray(x), jnp.full((BATCH,), 2.0))
    np.testing.assert_array_equal(out, np.where(member[:, None], 2.0 * x, x))
    np.testing.assert_array_equal(flag, member)


@pytest.mark.parametrize("compact", [True, False], ids=["compact", "whole"])
def test_when_any_compacted_is_differentiable(compact):
    x = jnp.asarray(np.where(np.arange(BATCH)[:, None] == 5, 1.0, -1.0) * np.ones((BATCH, 2)))
    c = jnp.full((BATCH,), 3.0)
    grad = jax.vmap(jax.grad(lambda x, c: jnp.sum(_gated_double(x, c, compact)[0])))(x, c)
    np.testing.assert_array_equal(grad, np.where(np.arange(BATCH)[:, None] == 5, 3.0, 1.0) * np.ones((BATCH, 2)))


def _always_all_pairs(px, py, radius_m, active, group, cell_m, band, margin):
    """``cells.band_of`` as if every band overflowed: the gate open and all
    pairs every substep (the reference of the rollouts)."""
    bd, _ = _band_of(px, py, radius_m, active, group, cell_m, band, margin)
    return bd.replace(overflow=jnp.asarray(True)), jnp.asarray(True)


_band_of = cells.band_of


def _rollout(params, state, n_steps, all_pairs):
    def run(state):
        def body(s, k):
            keys = jax.random.split(k, s.step.shape[0])
            return jax.vmap(lambda s, k: step(params, s, jnp.full((params.n_agents, 8), 0.3), key=k)[0])(s, keys), None

        return jax.lax.scan(body, state, jax.random.split(jax.random.key(0), n_steps))[0]

    cells.band_of = _always_all_pairs if all_pairs else _band_of
    try:
        return jax.jit(run)(state)
    finally:
        cells.band_of = _band_of


@pytest.mark.slow
@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32], ids=["f64", "f32"])
def test_rollouts_match_all_pairs_through_the_fallback(dtype):
    """Three tables of 80 sliders vmapped, 12 control steps under thrust: a
    sparse one (the cells run), a crowded one whose bands overflow (the
    batch falls back to all pairs in those substeps) and one in between;
    every state field as with all pairs every substep (the contact
    impulses, touches, events, peak impacts and closest approaches)."""
    params = default_world_params(A, dtype, size_m=(14.0, 14.0))
    states = []
    for seed, size in ((0, 14.0), (1, 3.9), (2, 8.0)):
        xy, _ = _table(seed, size, dtype=jnp.float64)
        s6 = np.zeros((A, 6))
        s6[:, 0], s6[:, 1], s6[:, 3], s6[:, 4] = (np.asarray(v) for v in xy)
        s6[:, 2] = np.random.default_rng(seed).uniform(-np.pi, np.pi, A)
        states.append(initial_world_state(params, jnp.asarray(s6, dtype), 200.0))
    state = jax.tree.map(lambda *v: jnp.stack(v), *states)
    radius = params.slider.platform.radius_m
    overflow = [
        bool(cells.pairs_of(BAND(s.sliders.state[:, 0], s.sliders.state[:, 1], radius, ~s.lost, jnp.arange(A))[0], A).overflow)
        for s in states
    ]
    assert overflow == [False, True, False]
    got = _rollout(params, state, 12, all_pairs=False)
    want = _rollout(params, state, 12, all_pairs=True)
    tol = AGREE_ATOL * 1e3 if dtype == jnp.float64 else AGREE_F32_ATOL
    if dtype == jnp.float32:
        # The crowded pack is chaotic: in float32 the sums' last bits (where
        # its band did not overflow) grew to 4e-4 m in 12 steps; float64
        # holds it to 1e-9. Compared on the other two tables.
        got, want = (jax.tree.map(lambda v: v[np.array([0, 2])], t) for t in (got, want))
    np.testing.assert_allclose(got.sliders.state, want.sliders.state, atol=tol)
    np.testing.assert_allclose(got.peak_impact_m_s, want.peak_impact_m_s, atol=tol)
    np.testing.assert_allclose(got.min_separation_m, want.min_separation_m, atol=tol)
    for name in ("touching", "pair_contact_events", "collision_count", "contact_event_count", "edge_hit_count"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert int(jnp.sum(got.collision_count[0])) > 0 and int(jnp.sum(got.collision_count[1])) > 0  # both resolved contacts
