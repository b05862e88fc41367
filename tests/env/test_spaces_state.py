"""Finite observation bounds, the global state, strict action validation and
per-scenario names (issue 12, adapter items): observations and ``state()`` stay
in their spaces over long random rollouts in every bundled scenario and mode;
each bad action gets its error (adapter) or fires nothing (functional env)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from env_case import MODES, SMALL, adapter

from formation.env import FormationEnv, env_names, make_config
from formation.env import actions as act_mod
from formation.env.bounds import state_names

#: Control steps of the random rollout per (scenario, mode), across resets.
ROLLOUT_STEPS = 200
#: Agreement of the adapter's state() with the functional env's (same float32 kernels).
STATE_TOL = 1e-6


def _check_in_space(space, x, what):
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)), what
    assert x.shape == space.shape and x.dtype == space.dtype, what
    assert np.all(x >= space.low) and np.all(x <= space.high), f"{what}: {x[(x < space.low) | (x > space.high)]}"


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", env_names())
def test_observations_and_state_stay_in_their_spaces(name, mode):
    env = adapter(name, mode)
    obs, _ = env.reset(seed=11)
    for step in range(ROLLOUT_STEPS):
        if not env.agents:
            obs, _ = env.reset()
        for a, o in obs.items():
            _check_in_space(env.observation_space(a), o, f"{name}/{mode} step {step} agent {a}")
        if step % 10 == 0:
            _check_in_space(env.state_space, env.state(), f"{name}/{mode} state at step {step}")
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    env.reset()


def test_metadata_name_is_the_scenarios():
    names = {n: adapter(n).metadata["name"] for n in env_names()}
    assert names == {n: n for n in env_names()}
    assert adapter(SMALL).metadata["render_modes"] == ["rgb_array", "human"]


def test_state_equals_functional_state_vector():
    env = adapter(SMALL, "wrench")
    env.reset(seed=5)
    env.step({a: np.full(3, 0.5, np.float32) for a in env.agents})
    want = np.asarray(env.fenv.state_vector(env.env_state))
    np.testing.assert_allclose(env.state(), want, atol=STATE_TOL)
    assert len(state_names(env.possible_agents)) == env.state_space.shape[0] == env.fenv.state_size


BAD_ACTIONS = [
    ("wrench", {"s2": np.zeros(3, np.float32)}, "unknown agent"),
    ("wrench", {"s1": np.array([np.nan, 0.0, 0.0], np.float32)}, "agent 's1'.*Box.*non-finite"),
    ("wrench", {"s1": np.array([np.inf, 0.0, 0.0], np.float32)}, "agent 's1'.*non-finite"),
    ("wrench", {"s1": np.zeros(8, np.float32)}, r"agent 's1'.*Box.*shape \(8,\), expected \(3,\)"),
    ("wrench", {"s1": "forward"}, "agent 's1'.*not numeric"),
    ("duty", {"s1": np.full(8, np.nan, np.float32)}, "agent 's1'.*non-finite"),
    ("duty", {"s1": np.zeros((1, 8), np.float32)}, r"agent 's1'.*shape \(1, 8\)"),
    ("motion", {"s1": 99}, r"agent 's1'.*Discrete\(7\).*not an integer in 0..6"),
    ("motion", {"s1": -1}, r"agent 's1'.*Discrete\(7\).*not an integer in 0..6"),
    ("motion", {"s1": 2.5}, "agent 's1'.*not an integer"),
    ("motion", {"s1": float("nan")}, "agent 's1'.*non-finite"),
    ("motion", {"s1": np.array([1])}, r"agent 's1'.*Discrete\(7\).*shape \(1,\)"),
]


@pytest.mark.parametrize("mode,actions,match", BAD_ACTIONS)
def test_bad_action_raises_naming_agent_and_space(mode, actions, match):
    env = adapter(SMALL, mode)
    env.reset(seed=0)
    before = env.state()
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    np.testing.assert_array_equal(env.state(), before)  # nothing was stepped


def test_valid_edge_actions_accepted():
    env = adapter(SMALL, "motion")
    env.reset(seed=0)
    env.step({"s1": np.int64(6)})
    env.step({"s1": 0})
    env.step({"s1": np.float32(3.0)})  # integral floats are indices
    env.reset()


@pytest.fixture(scope="module")
def started():
    """One reset state of the small scenario (any mode: actions are not in it)."""
    return FormationEnv(SMALL, make_config(action_mode="duty")).reset(jax.random.PRNGKey(0))[1]


@pytest.mark.parametrize(
    "mode,bad",
    [
        ("wrench", [[jnp.nan, 0.5, 0.5]]),
        ("wrench", [[0.5, jnp.inf, 0.5]]),
        ("duty", [[jnp.nan] + [1.0] * 7]),
        ("motion", [99]),
        ("motion", [-1]),
        ("motion", [jnp.nan]),
    ],
)
def test_functional_invalid_action_fires_nothing(started, mode, bad):
    env = FormationEnv(SMALL, make_config(action_mode=mode))
    bad = jnp.asarray(bad) if mode != "motion" or np.isnan(bad[0]) else jnp.asarray(bad, jnp.int32)
    mag, sat = env.command(started, bad)
    null_mag, _ = env.command(started, env.null_actions())
    np.testing.assert_array_equal(np.asarray(mag), np.asarray(null_mag))
    assert not bool(sat[0])
    assert bool(act_mod.invalid_actions(mode, bad)[0])
    assert not bool(act_mod.invalid_actions(mode, env.null_actions())[0])


@pytest.mark.parametrize("mode,shape", [("wrench", (3,)), ("duty", (1, 3)), ("motion", (1, 1))])
def test_functional_wrong_shape_raises(started, mode, shape):
    env = FormationEnv(SMALL, make_config(action_mode=mode))
    with pytest.raises(ValueError, match=f"{mode} actions must have shape"):
        env.command(started, jnp.zeros(shape))


def test_trained_controller_sees_the_envs_clipped_observation(small_env):
    """The ``trained`` policies rebuild the observation as the env does,
    clipped into the same bounds: with an identity "actor" the network's input
    equals the env's observation, also for a slider faster than the rate bound."""
    from formation import pipeline
    from formation.controllers import trained

    _, state = small_env.reset(jax.random.PRNGKey(2))
    fast = state.world.sliders.state.at[:, 3].set(4.0)  # 4 m/s body v_x: beyond RATE_BOUND x 0.5 m/s
    state = state.replace(world=state.world.replace(sliders=state.world.sliders.replace(state=fast)))
    key = jax.random.PRNGKey(3)
    env_obs, _ = small_env._observe(state.world_params, state.world, state.timeline, state.done, key=key)
    d = small_env.obs_size
    gains = {
        "actor/0/w": jnp.eye(d, dtype=jnp.float32),
        "actor/0/b": jnp.zeros((d,), jnp.float32),
        "table_size_m": jnp.asarray(small_env.scenario.table.size_m, jnp.float32),
        "duration_s": jnp.asarray(small_env.duration_s, jnp.float32),
    }
    raw, ctx = pipeline.perceive(small_env.scenario, state.world_params, state.world, state.timeline, key=key)
    seen = jax.vmap(trained._actor_out, in_axes=(None, 0, 0))(gains, raw, ctx)
    low, high = small_env.observation_bounds
    assert float(jnp.max(jnp.abs(env_obs[:, 4]))) == pytest.approx(float(high[4]))  # the clip acted
    np.testing.assert_allclose(np.asarray(seen), np.asarray(env_obs), atol=STATE_TOL)
    assert np.all(np.asarray(seen) >= low) and np.all(np.asarray(seen) <= high)
