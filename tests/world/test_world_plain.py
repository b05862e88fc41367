"""The plain substep loop (formation.world.plain): which loop runs, and that
a batched world step gives the masked loop's bits whichever ran: every
slider lifted and on the table (the plain loop kept), one grounding during
the step (the plain loop, then the masked one again), one lost at the start
(the masked loop only)."""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation.world import default_world_params, initial_world_state, plain, step

world_step = importlib.import_module("formation.world.step")

F32 = jnp.float32
PARAMS = default_world_params(2, F32, size_m=(4.0, 4.0))
N_ENVS = 2


def test_plain_or_masked_chooses_by_batch_size_start_and_end(monkeypatch):
    """Toy loops that say which ran: one environment and small batches run
    the masked one; a large batch runs the plain one when every ``ok`` holds,
    and the masked one again when ``bad`` holds for one."""
    plain_fn = lambda x, c: (x + c, jnp.ones((), jnp.int32))  # noqa: E731
    masked_fn = lambda x, c: (x + c, jnp.zeros((), jnp.int32))  # noqa: E731
    bad = lambda x, c, out: out[0] > 10.0  # noqa: E731

    def which(ok, x, c, n_sliders=1):
        run = lambda ok, x: plain.plain_or_masked(ok, bad, plain_fn, masked_fn, x, c, n_sliders=n_sliders)  # noqa: E731
        return np.asarray(jax.jit(jax.vmap(run))(ok, x)[1])

    ok, x = jnp.ones(4, bool), jnp.zeros(4)
    assert int(plain.plain_or_masked(True, bad, plain_fn, masked_fn, 0.0, 1.0, n_sliders=1)[1]) == 0
    monkeypatch.setattr(plain, "PLAIN_MIN_SLIDERS", 8)
    assert which(ok, x, 1.0).tolist() == [0] * 4  # 4 sliders: below the threshold
    assert which(ok, x, 1.0, n_sliders=2).tolist() == [1] * 4  # 8: plain
    assert which(ok.at[2].set(False), x, 1.0, n_sliders=2).tolist() == [0] * 4  # one not ok at the start
    assert which(ok, x.at[3].set(20.0), 1.0, n_sliders=2).tolist() == [0] * 4  # one bad at the end: again


def _tables(pressure_bar):
    rows = np.zeros((N_ENVS, 2, 6))
    rows[..., :2] = [[1.0, 1.0], [3.0, 2.5]]
    rows[..., 2] = [0.3, -2.0]
    rows[..., 3:5] = [[0.2, -0.1], [-0.3, 0.05]]
    rows[..., 5] = [0.4, -0.2]
    pressure = jnp.broadcast_to(jnp.asarray(pressure_bar, F32), (N_ENVS, 2))
    return jax.vmap(lambda s, p: initial_world_state(PARAMS, s, p))(jnp.asarray(rows, F32), pressure)


def _fly_both(in_use=None):
    """The batched step with the plain loop allowed (threshold 1) and not
    (the masked loop only), each compiled once, with spies on which loop
    ran: a function of the state that returns ``(allowed's result, the masked
    loop's, which loops ran)``. ``in_use``: ``(N_ENVS,)`` bool, or None."""
    ran = []
    loops, loops_plain = world_step._loops, world_step._loops_plain

    def spied(fn, name):
        def run(operand, consts):
            jax.debug.callback(lambda: ran.append(name))
            return fn(operand, consts)

        return run

    command = jnp.full((N_ENVS, 2, 8), 0.7, F32)  # every valve open: the most air drawn
    keys = jax.random.split(jax.random.key(3), N_ENVS)
    use = None if in_use is None else jnp.asarray(in_use)
    batched = lambda s: jax.vmap(lambda s, c, k, u: step(PARAMS, s, c, key=k, in_use=u))(s, command, keys, use)  # noqa: E731
    mp = pytest.MonkeyPatch()
    mp.setattr(world_step, "_loops", spied(loops, "masked"))
    mp.setattr(world_step, "_loops_plain", spied(loops_plain, "plain"))
    try:
        mp.setattr(plain, "PLAIN_MIN_SLIDERS", 1)
        state = _tables(200.0)
        allowed = jax.jit(batched).lower(state).compile()
        mp.setattr(plain, "PLAIN_MIN_SLIDERS", 10**12)
        masked_only = jax.jit(batched).lower(state).compile()
    finally:
        mp.undo()

    def fly(state):
        ran.clear()
        got = jax.device_get(allowed(state))
        jax.effects_barrier()
        which = list(dict.fromkeys(ran))
        want = jax.device_get(masked_only(state))
        jax.effects_barrier()
        return got, want, which

    return fly


@pytest.fixture(scope="module")
def flown():
    return _fly_both()


def _assert_same_bits(got, want):
    for (path, g), w in zip(jax.tree_util.tree_leaves_with_path(got), jax.tree.leaves(want)):
        if jax.dtypes.issubdtype(g.dtype, jax.dtypes.prng_key):
            continue
        np.testing.assert_array_equal(g, w, err_msg=jax.tree_util.keystr(path))


def test_every_slider_lifted_keeps_the_plain_loop(flown):
    got, want, which = flown(_tables(200.0))
    assert which == ["plain"]
    assert not np.asarray(got[0].sliders.grounded).any()
    _assert_same_bits(got, want)


def test_a_slider_grounding_in_the_step_flies_it_again_masked(flown):
    air = PARAMS.slider.air
    lift_bar = float(np.asarray(air.ambient_pressure_bar + air.lift_min_bar_gauge).ravel()[0])
    state = _tables(200.0)
    low = _tables(lift_bar + 1e-3)  # a hair above the lift: grounds within the step
    air_state = jax.tree.map(lambda h, lo: h.at[1, 0].set(lo[1, 0]), state.sliders.air, low.sliders.air)
    state = state.replace(sliders=state.sliders.replace(air=air_state))
    got, want, which = flown(state)
    assert which == ["plain", "masked"]
    grounded = np.asarray(got[0].sliders.grounded)
    assert grounded[1, 0] and grounded.sum() == 1
    _assert_same_bits(got, want)


def test_a_slider_lost_at_the_start_flies_masked(flown):
    state = _tables(200.0)
    state = state.replace(lost=state.lost.at[0, 1].set(True))
    got, want, which = flown(state)
    assert which == ["masked"]
    _assert_same_bits(got, want)


def test_an_environment_not_in_use_does_not_hold_the_batch_in_the_masked_loop():
    """A discarded environment (``in_use=False``) with a lost slider: the
    plain loop runs, and the environment in use gets the masked loop's bits."""
    state = _tables(200.0)
    state = state.replace(lost=state.lost.at[1, 1].set(True))
    got, want, which = _fly_both(in_use=[True, False])(state)
    assert which == ["plain"]
    _assert_same_bits(jax.tree.map(lambda v: v[0], got), jax.tree.map(lambda v: v[0], want))
