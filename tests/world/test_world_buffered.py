"""The substep's buffered stages (formation.buffered) under a large
vmap: the same flights as the plain program to float32 rounding, the same
events, the free loop still bit for bit the full loop's, and the plain
program's derivatives. Slow tier: each test compiles batched world steps."""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation import slider as slider_mod
from formation.params import default_params
from formation import buffered
from formation.world import default_world_params, initial_world_state, step

world_step = importlib.import_module("formation.world.step")

pytestmark = pytest.mark.slow

F32 = jnp.float32
PARAMS = default_world_params(2, F32, size_m=(4.0, 4.0))
N_ENVS = buffered.BUFFER_MIN_SLIDERS // 2  # 2 sliders a table: on the threshold
N_STEPS = 3
# float32 rounding, a few ulps of a coordinate of a few metres (or of a
# velocity of order 1 m/s) after N_STEPS x 50 substeps whose fusions round
# their last bit differently (fused multiply-adds, formation.buffered).
ROUNDING_RTOL = 1e-5
ROUNDING_ATOL = 1e-6


def _tables(rng, colliding):
    """``N_ENVS`` tables of 2: a colliding pair where ``colliding``, else
    two sliders 2 m apart drifting slowly (free flight)."""
    rows = np.zeros((N_ENVS, 2, 6))
    rows[..., :2] = np.where(colliding[:, None, None], [[1.4, 2.0], [2.0, 2.05]], [[1.0, 1.0], [3.0, 3.0]])
    rows[..., 2] = np.where(colliding[:, None], 0.0, rng.uniform(-np.pi, np.pi, (N_ENVS, 2)))  # colliding: head-on
    rows[..., 3] = np.where(colliding[:, None], [1.0, -1.0], 0.05)
    return jax.vmap(lambda s: initial_world_state(PARAMS, s, 200.0))(jnp.asarray(rows, F32))


def _rollout(state, command):
    def body(s, k):
        return jax.vmap(lambda s, c, k: step(PARAMS, s, c, key=k))(s, command, jax.random.split(k, N_ENVS))

    return jax.lax.scan(body, state, jax.random.split(jax.random.key(5), N_STEPS))


def _run(state, command):
    """The rollout's result, and how many conditionals its compiled program has."""
    # A new function each time: JAX caches traces by the function, and the
    # threshold or the patched free-flight test is not part of the key.
    compiled = jax.jit(lambda s, c: _rollout(s, c)).lower(state, command).compile()
    return jax.device_get(compiled(state, command)), compiled.as_text().count(" conditional(")


def test_buffered_flight_agrees_with_the_plain_program(monkeypatch):
    rng = np.random.default_rng(0)
    colliding = np.zeros(N_ENVS, bool)
    colliding[rng.choice(N_ENVS, 30, replace=False)] = True
    state = _tables(rng, colliding)
    command = jnp.asarray(rng.uniform(0, 0.3, (N_ENVS, 2, 8)), F32)
    got, n_buffered = _run(state, command)
    monkeypatch.setattr(buffered, "BUFFER_MIN_SLIDERS", 10**12)
    want, n_plain = _run(state, command)
    assert n_buffered > n_plain  # the buffered stages ran
    (s_got, ev_got), (s_want, ev_want) = got, want
    for name in ("state", "pose_residual"):
        np.testing.assert_allclose(
            getattr(s_got.sliders, name), getattr(s_want.sliders, name), rtol=ROUNDING_RTOL, atol=ROUNDING_ATOL, err_msg=name
        )
    np.testing.assert_allclose(s_got.air_used_kg, s_want.air_used_kg, rtol=ROUNDING_RTOL)
    for name in ("collision_count", "pair_contact_events", "edge_hit", "lost", "grounded"):
        np.testing.assert_array_equal(getattr(ev_got, name), getattr(ev_want, name), err_msg=name)
    assert np.asarray(ev_got.collision_count)[:, colliding].any()


def test_free_loop_matches_the_full_loop_bit_for_bit_when_buffered(monkeypatch):
    """All tables free: the free loop runs; forced to the full loop, the
    same result exactly (both fly the same buffered stages)."""
    rng = np.random.default_rng(1)
    state = _tables(rng, np.zeros(N_ENVS, bool))
    command = jnp.asarray(rng.uniform(0, 0.3, (N_ENVS, 2, 8)), F32)
    got, _ = _run(state, command)
    monkeypatch.setattr(world_step, "free_flight", lambda *args: jnp.asarray(False))
    want, _ = _run(state, command)
    assert not np.asarray(got[1].edge_hit).any() and not np.asarray(got[1].collision_count).any()
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(want)[0]]
    for path, w, g in zip(paths, jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
        assert np.array_equal(np.asarray(w), np.asarray(g), equal_nan=True), path


def test_buffered_derivatives_are_the_plain_programs(monkeypatch):
    """Forward and reverse derivatives of a batched control step (the
    slider's scan flies the same buffered stages) through the buffered path."""
    n = buffered.BUFFER_MIN_SLIDERS
    params = default_params(F32)
    rng = np.random.default_rng(2)
    s0 = np.zeros((n, 6))
    s0[:, 2] = rng.uniform(-np.pi, np.pi, n)
    s0[:, 3:5] = rng.normal(0, 0.3, (n, 2))
    s0 = jnp.asarray(s0, F32)
    sliders = jax.vmap(lambda s: slider_mod.initial_slider(s, 200.0, params))(s0)
    command = jnp.asarray(rng.uniform(0, 0.7, (n, 8)), F32)

    def final_x(state):
        return jnp.sum(slider_mod.batched_control_step(params, sliders.replace(state=state), command)[0].state[:, 0])

    def derivatives():
        # New functions each time (JAX caches traces by the function).
        grad = jax.jit(jax.grad(lambda s: final_x(s)))(s0)
        tangent = jax.jit(lambda s: jax.jvp(final_x, (s,), (jnp.ones_like(s),))[1])(s0)
        return np.asarray(grad), float(tangent)

    got = derivatives()
    monkeypatch.setattr(buffered, "BUFFER_MIN_SLIDERS", 10**12)
    want = derivatives()
    np.testing.assert_allclose(got[0], want[0], rtol=ROUNDING_RTOL, atol=ROUNDING_ATOL)
    np.testing.assert_allclose(got[1], want[1], rtol=ROUNDING_RTOL)
    assert np.abs(got[0]).max() > 0.0
