"""Gymnax-style env parameters (``formation/env/params.py``): the defaults fly
exactly as the static configuration; a sweep over reward weights, dispersion
and noise scales runs through one compiled function (traces counted) and
changes what it should; ``vmap`` over a batch of parameters; the PettingZoo
adapter takes them at construction and through ``reset(options=...)``
without a new trace."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation.env import AutoReset, EnvParams, FormationEnv, make_config
from formation.env import parallel
from formation.env.params import default_params
from env_case import SMALL, count_step_traces, fresh

#: Steps of the swept episode (enough for the reward and the noise to act).
STEPS = 6
#: goto_v1's nominal start: the centre of uniform(1, 3) x uniform(1, 3), heading 0.
NOMINAL_XY_M = (2.0, 2.0)


@pytest.fixture(scope="module")
def env():
    return AutoReset(FormationEnv("goto_v1", make_config(action_mode="duty")))  # no allocation: cheap to compile


@pytest.fixture(scope="module")
def swept(env):
    """One jitted episode as a function of the params, and a trace counter."""
    traces = []

    def episode(key, params):
        traces.append(1)  # runs once per trace, not per call
        obs0, state = env.reset(key, params)
        act = jnp.full((1, 8), 0.5).at[0, 4:].set(0.0)  # half the valves: air and motion

        def body(state, k):
            obs, state, rew, *_ = env.step(k, state, act, params)
            return state, (obs, rew)

        _, (obs, rew) = jax.lax.scan(body, state, jax.random.split(jax.random.PRNGKey(9), STEPS))
        return obs0, state.world.sliders.state, obs, rew

    return jax.jit(episode), traces


def test_default_params_draw_exactly_as_sample(env):
    """``params=None`` draws with ``formation.scenario.sample``, explicit params
    with ``sample_run``; at the default scales the two are bit-identical (the
    step reads only the reward weights, which ``None`` takes from the same
    :func:`default_params`)."""
    from formation.env.params import sample_run
    from formation.scenario import sample

    sc = env.scenario
    keys = jax.random.split(jax.random.PRNGKey(4), 4)
    want = jax.jit(jax.vmap(lambda k: sample(sc, k)[:2]))(keys)
    got = jax.jit(jax.vmap(lambda k: sample_run(sc, k, env.default_params())))(keys)
    for x, y in zip(jax.tree.leaves(want), jax.tree.leaves(got)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_sweep_does_not_recompile_and_changes_the_result(env, swept):
    episode, traces = swept
    key = jax.random.PRNGKey(1)
    base = env.default_params()
    runs = {
        "base": base,
        "air_cost": env.default_params(air_cost_per_g=1.0),
        "nominal_start": env.default_params(initial_dispersion=0.0),
        "noise_free": env.default_params(sensing_noise=0.0),
    }
    out = {k: jax.device_get(episode(key, p)) for k, p in runs.items()}
    assert len(traces) == 1, f"{len(traces)} traces for {len(runs)} parameter values"
    obs0, start, obs, rew = out["base"]
    # The reward's weights act: a dearer gram of air lowers every step's reward.
    assert np.all(out["air_cost"][3] < rew)
    np.testing.assert_array_equal(out["air_cost"][1], start)  # and nothing else changed
    # The dispersion scale acts: scale 0 starts at the nominal pose, scale 1 does not.
    s0 = out["nominal_start"][1]
    np.testing.assert_allclose(s0[0, :3], [*NOMINAL_XY_M, 0.0], atol=1e-6)
    assert not np.allclose(start[0, :2], NOMINAL_XY_M, atol=1e-2)
    # The noise scale acts: observations change, the world (same keys) does not.
    assert not np.array_equal(out["noise_free"][2], obs)
    np.testing.assert_array_equal(out["noise_free"][1], start)


def test_vmap_over_a_batch_of_params(env, swept):
    episode, traces = swept
    n = len(traces)
    costs = jnp.asarray([0.0, 0.5, 1.0])
    batch = jax.vmap(lambda c: env.default_params(air_cost_per_g=c))(costs)
    assert isinstance(batch, EnvParams) and batch.reward.air_cost_per_g.shape == (3,)
    _, _, _, rew = jax.jit(jax.vmap(episode, in_axes=(None, 0)))(jax.random.PRNGKey(1), batch)
    total = np.asarray(rew).sum(axis=(1, 2))
    assert total[0] > total[1] > total[2]
    assert len(traces) == n  # vmap batches the traced episode: no new trace of the Python function


def test_unknown_param_is_rejected():
    with pytest.raises(ValueError, match="unknown env parameters.*air_cost_per_g"):
        default_params(make_config(), air_cost=1.0)


#: Control steps of the adapter's episodes (air is drawn from the first).
ADAPTER_STEPS = 3


def _adapter_episode(env, seed, options=None):
    obs0, _ = env.reset(seed=seed, options=options)
    act = {a: np.array([0.3, 0.0, 0.0], np.float32) for a in env.possible_agents}
    rewards, obs = [], []
    for _ in range(ADAPTER_STEPS):
        o, r, *_ = env.step(act)
        rewards.append([r[a] for a in env.possible_agents])
        obs.append([o[a] for a in env.possible_agents])
    return np.asarray([obs0[a] for a in env.possible_agents]), np.asarray(rewards), np.asarray(obs)


def test_adapter_params_act_without_a_new_trace(monkeypatch):
    """Params given to the constructor or to ``reset(options=...)`` change the
    reward (a dearer gram of air) or the start (no dispersion) through the one
    traced kernel: the step's Python body is traced once (counted in it)."""
    traces = count_step_traces(monkeypatch)
    # The executable store off: a warm store would load the step untraced
    # (tests/test_executables.py counts that case: no trace, same trajectory).
    monkeypatch.setenv("FORMATION_EXECUTABLE_STORE", "off")
    # Fresh kernels for this test (the session's cached ones were traced before the patch).
    monkeypatch.setattr(parallel, "kernels", functools.lru_cache()(parallel.kernels.__wrapped__))
    env = fresh(SMALL)
    obs0, rew, obs = _adapter_episode(env, seed=3)
    dear = {"air_cost_per_g": 5.0}
    obs0_d, rew_d, obs_d = _adapter_episode(env, seed=3, options={"params": dear})
    assert np.all(rew_d < rew)  # the weight acts ...
    np.testing.assert_array_equal(obs_d, obs)  # ... and nothing else changed
    _, rew_c, _ = _adapter_episode(fresh(SMALL, params=dear), seed=3)
    np.testing.assert_array_equal(rew_c, rew_d)  # the constructor's params are the same params
    _, rew_again, _ = _adapter_episode(env, seed=3)  # reset options persist ...
    np.testing.assert_array_equal(rew_again, rew_d)
    # ... until replaced, here by a full EnvParams.
    obs0_n, _, _ = _adapter_episode(env, seed=3, options={"params": env.fenv.default_params(initial_dispersion=0.0)})
    assert not np.array_equal(obs0_n, obs0)  # the dispersion scale acts on the start
    assert len(traces) == 1, f"{len(traces)} traces of the adapter's step"


def test_adapter_rejects_bad_params():
    env = fresh(SMALL)
    with pytest.raises(ValueError, match="unknown env parameters.*air_cost_per_g"):
        env.reset(options={"params": {"air_cost": 1.0}})
    env.reset(options={"options": 1})  # other keys are ignored (PettingZoo's parallel_api_test passes this)
    assert float(env.params.reward.air_cost_per_g) == float(env.fenv.default_params().reward.air_cost_per_g)
    with pytest.raises(TypeError, match="params must be"):
        fresh(SMALL, params=1.0)
    batch = jax.vmap(lambda c: env.fenv.default_params(air_cost_per_g=c))(jnp.zeros(2))
    with pytest.raises(ValueError, match=r"params.*must be a scalar"):
        env.reset(options={"params": batch})
