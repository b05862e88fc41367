"""The free-flight test of formation.world.step: a control step that no
contact, edge or latch can touch runs without them, bit for bit the same."""

import dataclasses
import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation import slider as slider_mod
from formation.world import default_world_params, freeflight, initial_world_state, step

# The module, not the function `formation.world.step` that shadows it.
world_step = importlib.import_module("formation.world.step")

F32 = jnp.float32
KEY = jax.random.key(3)
PARAMS = default_world_params(4, F32, size_m=(4.0, 4.0))
N_STEPS = 6


def rows(xy, v=(0.0, 0.0)):
    """States at centres ``xy`` with body velocity ``v`` and mixed headings."""
    xy = np.asarray(xy, float)
    s = np.zeros((len(xy), 6))
    s[:, :2] = xy
    s[:, 2] = np.linspace(-3.0, 3.0, len(xy))
    s[:, 3:5] = v
    return initial_world_state(PARAMS, jnp.asarray(s, F32), 200.0)


def _drive_body(params, state, command):
    """The force bound and the body of a noise-free step of ``command``."""
    th = params.slider.thrusters
    from_pattern = world_step.pwm.control_pattern(command, th.max_thrust_n, params.slider.timing)
    coef, _ = slider_mod.drive_weights(th)
    force = freeflight.force_bound_n(from_pattern, coef)
    return force, slider_mod.body_of(params.slider, jnp.zeros((params.n_agents, 2), F32))


@jax.jit
def _free(state, command):
    return freeflight.free_flight(PARAMS, state, *_drive_body(PARAMS, state, command))


def _rollout(state, command):
    def body(s, k):
        s, ev = step(PARAMS, s, command, key=k)
        return s, ev

    return jax.lax.scan(body, state, jax.random.split(KEY, N_STEPS))


ROLLOUT = jax.jit(_rollout)
STEP = jax.jit(step)
SPREAD = [[1.0, 1.0], [3.0, 1.0], [1.0, 3.0], [3.0, 3.0]]
# Two thrusters of each slider half open: a slow drift.
COMMAND = jnp.asarray(np.tile([0.35, 0.0, 0.35, 0.0, 0.0, 0.0, 0.0, 0.0], (4, 1)), F32)


def test_spread_table_is_free_and_a_crowded_one_is_not():
    slow = (0.1, 0.0)  # 5 cm in the 0.5 s step
    assert bool(_free(rows(SPREAD, v=slow), COMMAND))
    # A pair 2 cm beyond contact: reachable within the step.
    near = [[1.0, 1.0], [1.37, 1.0], [1.0, 3.0], [3.0, 3.0]]
    assert not bool(_free(rows(near, v=slow), COMMAND))
    # A slider 1 cm from a bumper edge.
    edge = [[0.185, 1.0], [3.0, 1.0], [1.0, 3.0], [3.0, 3.0]]
    assert not bool(_free(rows(edge, v=slow), COMMAND))
    # Fast enough to reach the neighbour 2 m away within the 0.5 s step.
    assert not bool(_free(rows(SPREAD, v=(3.5, 0.0)), COMMAND))
    # A latch anywhere.
    latched = rows(SPREAD).replace(latch_root=jnp.asarray([-1, 0, -1, -1], jnp.int32))
    assert not bool(_free(latched, COMMAND))


@pytest.mark.slow  # its own compile of the full loop's rollout
def test_free_steps_match_the_full_loop_bit_for_bit(monkeypatch):
    """Over a rollout that starts free and drifts into an edge, the result
    equals the full loop's (the free test forced False) exactly."""
    start = rows(SPREAD, v=(0.6, 0.1))
    assert bool(_free(start, COMMAND))
    got = jax.device_get(ROLLOUT(start, COMMAND))
    monkeypatch.setattr(world_step, "free_flight", lambda *args: jnp.asarray(False))
    # A new function: JAX caches traces by the function, so jax.jit(_rollout)
    # would reuse ROLLOUT's trace (the patched test is not part of the key).
    want = jax.device_get(jax.jit(lambda s, c: _rollout(s, c))(start, COMMAND))
    edge_hits = np.asarray(got[1].edge_hit)
    assert edge_hits.any() and not edge_hits[0].any()  # both paths were taken
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(want)[0]]
    for path, w, g in zip(paths, jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
        assert np.array_equal(np.asarray(w), np.asarray(g), equal_nan=True), path


def test_bound_covers_the_flight():
    """reach_bound_m bounds the distance actually flown at full thrust."""
    params = default_world_params(4, F32, size_m=(40.0, 40.0))
    s = np.zeros((4, 6))
    s[:, :2] = [[10.0, 10.0], [30.0, 10.0], [10.0, 30.0], [30.0, 30.0]]
    s[:, 2] = [0.0, 1.0, 2.0, -2.5]
    s[:, 3:6] = [[0.5, 0.0, 0.0], [0.0, -0.3, 1.0], [0.2, 0.2, -2.0], [0.0, 0.0, 0.0]]
    state = initial_world_state(params, jnp.asarray(s, F32), 200.0)
    command = jnp.full((4, 8), 0.7, F32).at[:, 4:].set(0.0)
    force, body = _drive_body(params, state, command)
    bound = np.asarray(freeflight.reach_bound_m(params, state, force, body))
    new, _ = STEP(params, state, command, key=KEY)
    moved = np.hypot(*(np.asarray(new.sliders.state[:, :2]) - s[:, :2]).T)
    assert np.all(moved <= bound) and np.all(moved > 0.0)


def _substep_force_max(is_open, coef):
    """The largest substep's full-supply force, from the per-substep sums."""
    open_f = np.asarray(is_open, np.float64)
    c = np.asarray(coef, np.float64)
    fx, fy = np.einsum("san,an->sa", open_f, c[:, 0]), np.einsum("san,an->sa", open_f, c[:, 1])
    return np.max(np.hypot(fx, fy), axis=0)


#: Rounding allowance between the structured bound's float32 sums and the
#: per-substep sums in float64 (relative; the reach bound's slack is 1e-3).
FORCE_ROUNDING = 1e-5


def test_pattern_force_bound_is_the_largest_substep_force():
    """pattern_force_bound_n equals max_s |F_s| without stuck valves and
    bounds it with them (begun mid-step or not), for PWM and average
    actuation; without them the loose force_bound_n is never below it."""
    rng = np.random.default_rng(7)
    th0 = PARAMS.slider.thrusters
    for actuation in ("pwm", "average"):
        timing = dataclasses.replace(PARAMS.slider.timing, actuation=actuation)
        for trial in range(6):
            command = rng.uniform(-0.1, 0.8, (4, 8)) * (rng.uniform(size=(4, 8)) < 0.7)
            stuck = trial >= 3
            th = th0.replace(
                stuck_open=jnp.asarray(stuck & (rng.uniform(size=(4, 8)) < 0.15)),
                stuck_closed=jnp.asarray(stuck & (rng.uniform(size=(4, 8)) < 0.15)),
            )
            noise = jnp.asarray(rng.uniform(0.9, 1.1, (4, 8)), F32)
            coef, _ = slider_mod.drive_weights(th, noise)
            command = jnp.asarray(command, F32)
            bound = np.asarray(freeflight.pattern_force_bound_n(command, th, coef, timing))
            pattern = world_step.pwm.control_pattern(command, th.max_thrust_n, timing)
            loose = np.asarray(freeflight.force_bound_n(pattern, coef))
            begun = world_step.pwm.faults_begun(jnp.full((4, 8), 0.2, F32), jnp.asarray(0.0, F32), timing)
            for when in (None, begun):
                want = _substep_force_max(world_step.pwm.apply_faults(pattern, th.stuck_closed, th.stuck_open, when), coef)
                assert np.all(bound >= want * (1.0 - FORCE_ROUNDING)), (actuation, trial)
                if not stuck:
                    np.testing.assert_allclose(bound, want, rtol=FORCE_ROUNDING, atol=1e-7)
            if not stuck:
                assert np.all(loose >= bound * (1.0 - FORCE_ROUNDING))
