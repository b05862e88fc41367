"""The float32 tier: the package as users run it, with JAX's x64 flag off
(``tests/conftest.py`` says how the tier runs). A bundled scenario's
controllers succeed, and the env and the PettingZoo adapter step, with the
dtypes production gives (float32 values, int32 indices)."""

import jax
import jax.numpy as jnp
import numpy as np
from pettingzoo.test import parallel_api_test

from formation.env import AutoReset, FormationEnv, make_config, parallel_env
from formation.rollout import run_batch, run_keys
from formation.scenario import load
from formation.tasks import SUCCEEDED

RUNS = 16
SEED = 2024
#: Runs of docking_v1 that must succeed in float32 (the x64 tier asks >= 95 % of 200).
MIN_SUCCEEDED = 15


def test_x64_is_off():
    assert not jax.config.jax_enable_x64
    assert jnp.asarray(1.0).dtype == jnp.float32 and jnp.arange(3).dtype == jnp.int32


def test_bundled_docking_succeeds_in_float32():
    scenario = load("docking_v1")
    out = run_batch(scenario, run_keys(SEED, 0, RUNS))
    assert int(out["success"].sum()) >= MIN_SUCCEEDED, out["phase_failure"]
    assert np.all(out["phase_status"][out["success"]] == SUCCEEDED)
    for k, v in out.items():
        assert v.dtype in (np.float32, np.int32, np.bool_), (k, v.dtype)
        if k == "min_separation_m":  # (runs, A, A): inf on the diagonal (no pair), as documented
            eye = np.eye(v.shape[-1], dtype=bool)
            assert np.all(np.isposinf(v[:, eye])) and np.all(np.isfinite(v[:, ~eye])), k
        elif v.dtype == np.float32 and not k.startswith("phase_"):  # phase times are NaN when not reached
            assert np.all(np.isfinite(v)), k


def test_env_steps_and_autoresets_in_float32():
    env = AutoReset(FormationEnv("goto_v1", make_config(action_mode="duty")))
    obs, state = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    actions = jnp.full((1, 8), 0.25)
    for k in jax.random.split(jax.random.PRNGKey(1), env.max_steps):
        obs, state, rew, term, trunc, info = step(k, state, actions)
    assert obs.dtype == rew.dtype == jnp.float32 and state.step.dtype == jnp.int32
    assert bool(info["episode_done"]) and int(state.step) == 0  # the episode ended at max_steps and restarted
    assert np.all(np.isfinite(np.asarray(info["final_obs"])))


def test_parallel_api_in_float32():
    env = parallel_env(scenario="goto_v1", action_mode="wrench")
    parallel_api_test(env, num_cycles=30)
    obs, _ = env.reset(seed=1)
    assert obs["s1"].dtype == np.float32
