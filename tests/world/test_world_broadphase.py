"""The sort-and-sweep broad phase resolves the same contacts as all pairs, and
the batch-level branches are exact under vmap and differentiable."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from formation.world import broadphase  # noqa: E402
from formation.world.contact import any_overlap, disc_contacts_xy  # noqa: E402

AGREE_ATOL = 1e-12  # m, m/s: the same impulses summed in another order
A = 80  # above broadphase.SWEEP_MIN_AGENTS


def _table(seed, size_m):
    rng = np.random.default_rng(seed)
    px, py = rng.uniform(0.2, size_m - 0.2, (2, A))
    vx, vy = rng.normal(0, 0.5, (2, A))
    radius = np.full(A, 0.175)
    w = 1.0 / rng.uniform(3.0, 6.0, A)
    w[:3] = 0.0  # three grounded discs
    active = np.ones(A, bool)
    active[3] = False  # one lost
    return tuple(jnp.asarray(v) for v in (px, py, vx, vy)), (jnp.asarray(radius), jnp.asarray(w), jnp.asarray(0.5), jnp.asarray(active))


@pytest.mark.parametrize("size_m", [12.0, 6.0, 2.0], ids=["sparse", "dense", "packed"])
def test_sweep_matches_all_pairs(size_m):
    for seed in range(3):
        xy, consts = _table(seed, size_m)
        want = disc_contacts_xy(*xy, *consts)
        got_xy, got_hit = jax.jit(broadphase.contacts, static_argnums=0)(1, xy, consts)
        np.testing.assert_allclose(np.stack(got_xy), np.stack(want[:4]), atol=AGREE_ATOL)
        np.testing.assert_array_equal(got_hit, want[4])
        assert bool(broadphase.any_within_reach(xy[0], xy[1], consts[0], consts[3])) >= bool(
            any_overlap(xy[0], xy[1], consts[0], consts[3])
        )
    # Sparse: the sweep itself ran; packed (80 discs on 4 m^2): the window
    # overflowed and all pairs ran.
    _, overflow = broadphase.sweep_pairs(xy[0], xy[1], consts[0], broadphase.SWEEP_WINDOW)
    assert bool(overflow) == (size_m == 2.0) or size_m == 6.0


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


@pytest.mark.parametrize("size_m", [12.0, 2.0], ids=["sweep", "packed"])
def test_latch_groups_exchange_no_impulses_in_the_sweep(size_m):
    # Every disc latched to its neighbour in index order (pairs 2k, 2k+1 one
    # group): the sweep and all pairs agree with the groups, and no pair of
    # one group is hit.
    xy, consts = _table(1, size_m)
    group = jnp.asarray(np.arange(A) // 2, jnp.int32)
    want = disc_contacts_xy(*xy, *consts, group)
    got_xy, got_hit = jax.jit(broadphase.contacts, static_argnums=0)(1, xy, (*consts, group))
    np.testing.assert_allclose(np.stack(got_xy), np.stack(want[:4]), atol=AGREE_ATOL)
    np.testing.assert_array_equal(got_hit, want[4])
    same = np.asarray(group)[:, None] == np.asarray(group)[None, :]
    assert not np.asarray(got_hit)[same].any()
    free = disc_contacts_xy(*xy, *consts)[4]
    assert np.asarray(free)[same & ~np.eye(A, dtype=bool)].any() or size_m == 12.0  # packed: groups did touch


def _gated_double(x, c):
    """``when_any`` on ``x[0] > 0``: scales ``x`` by ``c`` and flags it (the
    identity with a False flag where ``x[0] <= 0``, as ``when_any`` asks)."""

    def fn(x, c):
        return jnp.where(x[0] > 0, x * c, x), x[0] > 0

    return broadphase.when_any(x[0] > 0, fn, x, c)


GATED = jax.jit(jax.vmap(_gated_double))
BATCH = 2 * broadphase.COMPACT_MIN_BATCH  # compacted: capacity 8 of 128


@pytest.mark.parametrize("n_members", [0, 3, broadphase.compact_capacity(BATCH), BATCH // 2, BATCH])
def test_when_any_runs_on_its_members_only_at_every_count(n_members):
    """None, a few (gathered and scattered back), exactly the capacity, and
    more than it (the whole batch): each member scaled, every other member
    unchanged with a False flag, in any order of members."""
    rng = np.random.default_rng(n_members)
    x = rng.uniform(0.5, 1.5, (BATCH, 3))
    member = np.zeros(BATCH, bool)
    member[rng.choice(BATCH, n_members, replace=False)] = True
    x[~member, 0] *= -1.0
    out, flag = GATED(jnp.asarray(x), jnp.full((BATCH,), 2.0))
    np.testing.assert_array_equal(out, np.where(member[:, None], 2.0 * x, x))
    np.testing.assert_array_equal(flag, member)


def test_when_any_compacted_is_differentiable():
    x = jnp.asarray(np.where(np.arange(BATCH)[:, None] == 5, 1.0, -1.0) * np.ones((BATCH, 2)))
    c = jnp.full((BATCH,), 3.0)
    grad = jax.vmap(jax.grad(lambda x, c: jnp.sum(_gated_double(x, c)[0])))(x, c)
    np.testing.assert_array_equal(grad, np.where(np.arange(BATCH)[:, None] == 5, 3.0, 1.0) * np.ones((BATCH, 2)))
