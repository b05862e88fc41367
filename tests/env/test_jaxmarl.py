"""The JaxMARL wrapper against the real ``jaxmarl`` package: it is a
``MultiAgentEnv``, steps under ``jit`` and ``vmap`` with dict observations and
``dones["__all__"]``, gives available actions in the discrete mode, and
jaxmarl's own ``LogWrapper`` runs on it through an episode's end."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("jaxmarl", reason="needs jaxmarl (docs/env.md, Wrappers)")
from jaxmarl.environments.multi_agent_env import MultiAgentEnv  # noqa: E402
from jaxmarl.wrappers.baselines import LogWrapper  # noqa: E402

from formation.env.jaxmarl_env import JaxMARLEnv  # noqa: E402

#: A short episode: goto_v1 truncated after this many steps (the auto-reset is reached).
MAX_STEPS = 5
N_ENVS = 3


@pytest.fixture(scope="module")
def env():
    return JaxMARLEnv("goto_v1", action_mode="motion", max_steps=MAX_STEPS)


def _actions(env, key):
    return {a: env.action_space(a).sample(k) for a, k in zip(env.agents, jax.random.split(key, env.num_agents))}


def test_is_a_multi_agent_env_with_dict_spaces(env):
    assert isinstance(env, MultiAgentEnv) and env.agents == ["s1"] and env.num_agents == 1
    assert env.name == "goto_v1"
    assert env.action_space("s1").n == 7
    assert env.observation_space("s1").shape == (env.core.obs_size,)
    assert hash(env) == hash(JaxMARLEnv("goto_v1", action_mode="motion", max_steps=MAX_STEPS))


def test_steps_under_jit_and_vmap_and_auto_resets(env):
    def rollout(key):
        obs, state = env.reset(key)

        def body(carry, k):
            obs, state = carry
            k_act, k_step = jax.random.split(k)
            obs, state, rew, dones, infos = env.step(k_step, state, _actions(env, k_act))
            return (obs, state), (obs["s1"], rew["s1"], dones["s1"], dones["__all__"], state.env.step, infos["alive"][0])

        return jax.lax.scan(body, (obs, state), jax.random.split(key, MAX_STEPS + 2))[1]

    obs, rew, done, done_all, step, alive = jax.device_get(jax.jit(jax.vmap(rollout))(jax.random.split(jax.random.PRNGKey(0), N_ENVS)))
    assert obs.shape == (N_ENVS, MAX_STEPS + 2, env.core.obs_size) and rew.shape == (N_ENVS, MAX_STEPS + 2)
    low, high = env.core.observation_bounds
    assert np.all(obs >= low) and np.all(obs <= high) and np.all(np.isfinite(rew))
    # Truncated at MAX_STEPS (unless a random flight ended sooner), then JaxMARL's auto-reset restarts it.
    assert np.all(done_all.any(axis=1)) and np.array_equal(done, done_all)
    assert np.array_equal(alive, ~done)  # the functional env's alive mask
    first = np.argmax(done_all, axis=1)
    assert np.all(step[np.arange(N_ENVS), first] == 0)  # the state returned with done is the new episode's


def test_available_actions_in_the_discrete_mode(env):
    _, state = env.reset(jax.random.PRNGKey(1))
    avail = env.get_avail_actions(state)
    assert avail["s1"].shape == (7,) and bool(jnp.all(avail["s1"]))
    done = state.replace(env=state.env.replace(done=jnp.ones((1,), bool)))
    assert np.asarray(env.get_avail_actions(done)["s1"]).tolist() == [False] * 6 + [True]
    cont = JaxMARLEnv("goto_v1", action_mode="wrench", max_steps=MAX_STEPS)
    assert cont.action_space("s1").shape == (3,)


def test_jaxmarl_log_wrapper_runs_on_our_env(env):
    log = LogWrapper(env)

    def rollout(key):
        obs, state = log.reset(key)

        def body(state, k):
            k_act, k_step = jax.random.split(k)
            obs, state, rew, dones, info = log.step(k_step, state, _actions(env, k_act))
            return state, (info["returned_episode"], info["returned_episode_returns"], info["returned_episode_lengths"], rew["s1"])

        return jax.lax.scan(body, state, jax.random.split(key, MAX_STEPS + 1))[1]

    ended, returns, lengths, rew = jax.device_get(jax.jit(rollout)(jax.random.PRNGKey(2)))
    t = int(np.argmax(ended[:, 0]))
    assert ended[t, 0] and lengths[t, 0] == t + 1
    np.testing.assert_allclose(returns[t, 0], rew[: t + 1].sum(), rtol=1e-5)
