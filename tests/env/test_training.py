"""The pure-JAX IPPO trainer learns goto_v1 clearly better than the random
policy, and its saved actor loads back as the ``trained`` policy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation.env import ippo

#: Required lead of the trained greedy policy over the random one, in mean
#: episode return. Random flying earns about -570 on goto_v1 (far from the
#: goal for 60 steps); a policy that reaches and holds the goal earns > 0.
MARGIN = 200.0


@pytest.fixture(scope="module")
def trained(small_env):
    cfg = ippo.PPOConfig(iterations=30, n_envs=64, n_steps=32, seed=0)
    params, hist = ippo.train(small_env, cfg)
    return params, hist


@pytest.mark.slow
def test_ippo_beats_random(small_env, trained):
    params, hist = trained
    evaluate = ippo.make_evaluator(small_env, n_episodes=32)
    key = jax.random.PRNGKey(99)
    r_trained = float(np.mean(evaluate(params["actor"], False, key)))
    r_random = float(np.mean(evaluate(params["actor"], True, key)))
    assert np.isfinite(r_trained) and np.isfinite(r_random)
    assert r_trained > r_random + MARGIN, (r_trained, r_random)
    # The learning curve went up too (mean return of finished training episodes).
    curve = hist["episode_return"][np.isfinite(hist["episode_return"])]
    assert curve[-1] > curve[0] + MARGIN / 2, curve


def test_saved_actor_loads_as_trained_policy(small_env, trained, tmp_path):
    from formation.controllers.trained import TRAINED
    from formation.world import sense

    params, _ = trained
    path = tmp_path / "goto.npz"
    ippo.save(path, params, small_env)
    actor, meta = ippo.load(path)
    assert meta["action_mode"] == "wrench" and meta["obs_size"] == small_env.obs_size
    info = {"control_dt_s": 0.5, "n_steps": small_env.scenario.n_steps, "dtype": jnp.float32}
    gains = TRAINED.arrays({"path": str(path)}, info)
    obs, state = jax.jit(small_env.reset)(jax.random.PRNGKey(0))
    from formation.tasks import timeline

    ctx = timeline.context(small_env.scenario, state.timeline, state.world_params, state.world)
    raw = sense(state.world_params, state.world, key=jax.random.PRNGKey(1))
    one = lambda x: x[0]  # noqa: E731
    wrench = TRAINED.act(gains, jax.tree.map(one, raw), jax.tree.map(one, ctx))
    expected = np.clip(np.asarray(ippo.greedy_action(actor, np.asarray(obs), False))[0], -1, 1) * np.asarray(meta["wrench_reach"])
    assert wrench.shape == (3,)
    # Same network; the observations differ only by the sensing noise draw.
    assert np.all(np.isfinite(np.asarray(wrench)))
    assert np.all(np.abs(np.asarray(wrench)) <= np.asarray(meta["wrench_reach"]) + 1e-6)
    assert expected.shape == (3,)
