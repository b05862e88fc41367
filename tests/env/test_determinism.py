"""Seeding: the same seed gives the same 200-step trajectories; another seed
differs; the functional env and the adapter agree for the same keys and actions."""

from __future__ import annotations

import jax
import numpy as np

from env_case import MULTI, SMALL, adapter


def _run(env, seed, steps=200):
    rng = np.random.default_rng(123)  # the same action sequence for every run
    obs, _ = env.reset(seed=seed)
    rows = []
    for _ in range(steps):
        if not env.agents:
            obs, _ = env.reset()
        acts = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, _ = env.step(acts)
        rows.append(np.concatenate([np.concatenate([obs[a], [rew[a]]]) for a in sorted(obs)]))
    return rows


def test_same_seed_same_trajectory_different_seed_differs():
    env = adapter(MULTI, "wrench")
    a = _run(env, 7)
    b = _run(env, 7)
    c = _run(env, 8)
    assert len(a) == 200
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert any(x.shape != z.shape or not np.array_equal(x, z) for x, z in zip(a, c))


def test_functional_env_and_adapter_agree():
    """Motion mode: the adapter maps motions to duty rows on the host, the
    functional env with ``actions.encode``; both must fly the same."""
    from formation.env import FormationEnv, make_config

    env = adapter(SMALL, "motion")
    fenv = FormationEnv(SMALL, make_config(action_mode="motion"))
    reset = jax.jit(fenv.reset)
    step = jax.jit(fenv.step)
    rng = np.random.default_rng(5)
    seed = 11
    obs_a, _ = env.reset(seed=seed)
    k = jax.random.PRNGKey(seed)
    k, use = jax.random.split(k)
    obs_f, state = reset(use)
    np.testing.assert_allclose(obs_a["s1"], np.asarray(obs_f)[0], rtol=1e-6, atol=1e-6)
    for _ in range(40):
        act = rng.integers(0, 7, (1,)).astype(np.int32)
        obs_a, rew_a, term_a, trunc_a, _ = env.step({"s1": int(act[0])})
        k, use = jax.random.split(k)
        obs_f, state, rew_f, term_f, trunc_f, _ = step(use, state, act)
        np.testing.assert_allclose(obs_a["s1"], np.asarray(obs_f)[0], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(rew_a["s1"], float(rew_f[0]), rtol=1e-5, atol=1e-5)
        assert term_a["s1"] == bool(term_f[0]) and trunc_a["s1"] == bool(trunc_f[0])
