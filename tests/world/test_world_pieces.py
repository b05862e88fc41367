"""The batched world flown in pieces (formation.world.in_pieces): the whole
batch's results, bit for bit for a small batch, to float32 rounding for one
on the buffered stages' threshold and compacting its contact work; how a
batch is cut; arguments it refuses. The flights are slow
tier (each compiles batched world rollouts at two sizes); the rest compiles
nothing."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation import buffered
from formation.world import broadphase, default_world_params, in_pieces, initial_world_state, step
from formation.world.pieces import MAX_PIECES, default_pieces, split_count

F32 = jnp.float32
N_AGENTS = 4
N_STEPS = 2
# float32 rounding (as tests/world/test_world_buffered.py): a few ulps of a
# coordinate of a few metres or a velocity of order 1 m/s, where a piece
# runs its contact work on gathered tables and the whole batch on all.
ROUNDING_RTOL = 1e-5
ROUNDING_ATOL = 1e-6


def test_split_count_is_the_largest_divisor_up_to_the_pieces():
    assert split_count(4096, 2) == 2
    assert split_count(4096, 4) == 4
    assert split_count(6, 4) == 3
    assert split_count(7, 2) == 1  # a prime batch is one call
    assert split_count(1, 4) == 1
    assert split_count(3, 8) == 3
    assert 1 <= default_pieces() <= MAX_PIECES
    assert split_count(4096) == default_pieces() or 4096 % default_pieces()


def test_in_pieces_refuses_axes_it_cannot_cut():
    f = in_pieces(lambda x, y: x, 2, in_axes=(0, 1))
    with pytest.raises(ValueError, match="in_axes"):
        f(np.zeros(4), np.zeros(4))
    with pytest.raises(ValueError, match="leading axes differ"):
        in_pieces(lambda x, y: x, 2)(np.zeros(4), np.zeros(6))


def _flight(n_envs):
    """A jitted rollout of ``n_envs`` tables of 4 sliders (random headings,
    velocities and commands, each table its own keys) and its arguments."""
    params = default_world_params(N_AGENTS, F32, size_m=(4.0, 4.0))
    rng = np.random.default_rng(3)
    rows = np.zeros((n_envs, N_AGENTS, 6))
    rows[..., :2] = [[1.0, 1.0], [3.0, 1.0], [1.0, 3.0], [3.0, 3.0]]
    rows[..., 2] = rng.uniform(-np.pi, np.pi, (n_envs, N_AGENTS))
    rows[..., 3:5] = rng.normal(0.0, 0.3, (n_envs, N_AGENTS, 2))
    state = jax.vmap(lambda s: initial_world_state(params, s, 200.0))(jnp.asarray(rows, F32))
    command = jnp.asarray(rng.uniform(0.0, 0.7, (n_envs, N_AGENTS, 8)), F32)
    batched = jax.vmap(lambda s, c, k: step(params, s, c, key=k))

    @jax.jit
    def rollout(state, command, keys):
        def body(carry, _):
            s, ks = carry
            ks = jax.vmap(jax.random.split)(ks)
            s, events = batched(s, command, ks[:, 1])
            return (s, ks[:, 0]), events

        (s, _), events = jax.lax.scan(body, (state, keys), None, length=N_STEPS)
        return s, jax.tree.map(lambda x: jnp.moveaxis(x, 0, 1), events)  # events batched on axis 0

    return rollout, (state, command, jax.random.split(jax.random.key(11), n_envs))


@pytest.mark.slow
@pytest.mark.parametrize(
    "n_envs, exact",
    [
        # 32 sliders, pieces of 16: below the buffered stages' threshold and
        # the contact work's compaction: every path the whole batch's.
        (8, True),
        # Pieces on the buffered threshold, as the whole; both compact.
        (2 * buffered.BUFFER_MIN_SLIDERS // N_AGENTS, False),
    ],
)
def test_pieces_fly_the_whole_batch(n_envs, exact):
    assert n_envs < broadphase.COMPACT_MIN_BATCH or not exact
    rollout, args = _flight(n_envs)
    whole = jax.device_get(rollout(*args))
    halves = jax.device_get(in_pieces(rollout, 2)(*args))
    assert jax.tree.structure(whole) == jax.tree.structure(halves)
    for a, b in zip(jax.tree.leaves(whole), jax.tree.leaves(halves)):
        assert a.shape == b.shape and a.dtype == b.dtype
        if exact or a.dtype.kind != "f":
            np.testing.assert_array_equal(a, b)  # NaN-aware
        else:
            np.testing.assert_allclose(a, b, rtol=ROUNDING_RTOL, atol=ROUNDING_ATOL)


@pytest.mark.slow
def test_unbatched_arguments_pass_whole_to_every_piece():
    f = jax.jit(lambda x, scale: x * scale[0] + scale[1])
    x, scale = jnp.arange(12.0, dtype=F32), jnp.asarray([2.0, 1.0], F32)
    np.testing.assert_array_equal(in_pieces(f, 3, in_axes=(0, None))(x, scale), f(x, scale))
