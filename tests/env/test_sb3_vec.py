"""The batched SB3 vector env (``formation/env/sb3_vec.py``): SB3's vec-env
contract (shapes, spaces, ``terminal_observation`` and ``TimeLimit.truncated``
at an episode's end, the returned observation is the next episode's),
seeding, SB3's own ``VecCheckNan`` and ``VecMonitor`` wrappers, PPO
learning through it for a few hundred steps, and traced env parameters
(shared or per environment) that change the rewards or the starts without a
new trace of the step."""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="needs stable-baselines3 (the rl extra)")
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.vec_env import VecCheckNan, VecEnv, VecMonitor  # noqa: E402

from env_case import MULTI, count_step_traces  # noqa: E402
from formation.env import sb3_vec  # noqa: E402
from formation.env.sb3_vec import FormationVecEnv  # noqa: E402

#: A short episode, so the tests cross episode ends.
MAX_STEPS = 5
N_ENVS = 2


@pytest.fixture(scope="module")
def step_traces():
    """Traces of the env's step (``count_step_traces``) in this module's vector
    kernels, which are fresh (kernels cached before the patch would not count):
    every test here shares them, so they compile once for the module."""
    with pytest.MonkeyPatch.context() as mp:
        traces = count_step_traces(mp)
        mp.setattr(sb3_vec, "vec_kernels", functools.lru_cache()(sb3_vec.vec_kernels.__wrapped__))
        yield traces


def _vec():
    return FormationVecEnv(MULTI, N_ENVS, action_mode="motion", max_steps=MAX_STEPS, resample_every=3)


@pytest.fixture(scope="module")
def vec(step_traces):
    return _vec()


def _run(vec, seed, steps):
    vec.seed(seed)
    obs = vec.reset()
    rng = np.random.default_rng(0)
    rows = [obs]
    for _ in range(steps):
        obs, rew, done, infos = vec.step(rng.integers(0, 7, vec.num_envs))
        rows.append((obs, rew, done, infos))
    return rows


def test_vec_env_contract(vec):
    assert isinstance(vec, VecEnv) and vec.num_envs == N_ENVS * 4
    obs = vec.reset()
    assert obs.shape == (vec.num_envs,) + vec.observation_space.shape and obs.dtype == np.float32
    assert all(vec.observation_space.contains(o) for o in obs)
    rows = _run(vec, 1, MAX_STEPS + 2)
    for t, (obs, rew, done, infos) in enumerate(rows[1:], start=1):
        assert obs.shape == rows[0].shape and rew.shape == done.shape == (vec.num_envs,)
        assert isinstance(infos, list) and len(infos) == vec.num_envs
        assert all(vec.observation_space.contains(o) for o in obs)
        # Every sub-environment of an environment ends together (black death), here by truncation at MAX_STEPS.
        assert done.tolist() == [t == MAX_STEPS] * vec.num_envs
        for i in np.flatnonzero(done):
            term = infos[i]["terminal_observation"]
            assert term.shape == vec.observation_space.shape
            assert infos[i]["TimeLimit.truncated"] is True
            assert not np.array_equal(term, obs[i])  # the returned observation is the new episode's
            costs = infos[i]["episode_costs"]  # the episode's sums, reported at its end only
            assert set(costs) == set(sb3_vec.EPISODE_COSTS) and costs["air_used_g"] > 0.0  # floating draws air
            assert costs["contacts"] >= 0.0 and costs["edge_hits"] >= 0.0
        for i in np.flatnonzero(~done):
            assert infos[i] == {}
    assert vec.get_attr("render_mode") == [None] * vec.num_envs
    assert vec.env_is_wrapped(VecMonitor) == [False] * vec.num_envs


def test_same_seed_same_trajectory(vec):
    a, b, c = _run(vec, 7, 8), _run(vec, 7, 8), _run(vec, 8, 8)
    np.testing.assert_array_equal(a[0], b[0])
    for x, y in zip(a[1:], b[1:]):
        np.testing.assert_array_equal(x[0], y[0])
        np.testing.assert_array_equal(x[1], y[1])
    assert not np.array_equal(a[0], c[0])


def test_sb3_wrappers_and_ppo(vec):
    venv = VecMonitor(VecCheckNan(vec, raise_exception=True))
    model = PPO("MlpPolicy", venv, n_steps=MAX_STEPS * 2, batch_size=16, n_epochs=1, verbose=0, device="cpu", seed=0)
    model.learn(total_timesteps=MAX_STEPS * 2 * vec.num_envs * 2)
    eps = list(model.ep_info_buffer)
    assert len(eps) >= vec.num_envs  # VecMonitor logged every sub-environment's episodes
    assert all(e["l"] == MAX_STEPS and np.isfinite(e["r"]) for e in eps)


def _rewards(vec, seed, steps=3):
    """The first observation and ``steps`` rewards under fixed actions (every agent forward)."""
    vec.seed(seed)
    obs0 = vec.reset()
    rewards = [vec.step(np.zeros(vec.num_envs, np.int64))[1] for _ in range(steps)]
    return obs0, np.asarray(rewards)


def test_params_act_without_a_new_trace(step_traces):
    """A dearer gram of air (for every environment, then for one) lowers the
    rewards and changes nothing else; no dispersion changes the start; the
    step's Python body is traced once for all of them (counted in it), and for
    the module's other tests too (a vector env of its own, on the module's kernels)."""
    traces = step_traces
    vec = _vec()
    obs0, rew = _rewards(vec, 3)
    vec.set_params({"air_cost_per_g": 5.0})
    obs0_d, rew_d = _rewards(vec, 3)
    np.testing.assert_array_equal(obs0_d, obs0)
    assert np.all(rew_d < rew)  # every agent fires: every reward is dearer
    # One value per environment: environment 0 at the default price, environment 1 dearer.
    default = vec.env.default_params()
    per_env = default.replace(reward=default.reward.replace(air_cost_per_g=jnp.asarray([default.reward.air_cost_per_g, 5.0])))
    vec.set_params(per_env)
    _, rew_e = _rewards(vec, 3)
    a = vec.n_agents
    np.testing.assert_allclose(rew_e[:, :a], rew[:, :a], rtol=1e-6)
    np.testing.assert_allclose(rew_e[:, a:], rew_d[:, a:], rtol=1e-6)
    vec.set_params({"initial_dispersion": 0.0})
    obs0_n, _ = _rewards(vec, 3)
    assert not np.array_equal(obs0_n, obs0)  # the dispersion scale acts on the start
    assert len(traces) == 1, f"{len(traces)} traces of the vector env's step"


def test_bad_params_are_rejected(vec):
    with pytest.raises(ValueError, match="unknown env parameters.*air_cost_per_g"):
        vec.set_params({"air_cost": 1.0})
    batch = vec.env.default_params(air_cost_per_g=jnp.zeros(N_ENVS + 1))
    with pytest.raises(ValueError, match=rf"air_cost_per_g.*shape \({N_ENVS},\)"):
        vec.set_params(batch)
    with pytest.raises(TypeError, match="params must be"):
        vec.set_params(1.0)
