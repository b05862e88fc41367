"""The competitive task (``pursuit``, ``scenarios/pursuit_v1.toml``) and the
16-slider scenario (``scenarios/grid16_v1.toml``): they load, step in the env
with per-agent rewards, and fly with their classical controllers (slow)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation.env import FormationEnv, make_config
from formation.scenario import ScenarioError, load, loads, resolve
from formation.tasks import TASKS

PURSUER, EVADER = 0, 1
STEPS = 6
#: float32 sums of the two sides' rewards.
ZERO_SUM_TOL = 1e-5


def test_pursuit_is_registered_and_validates():
    assert "pursuit" in TASKS
    text = resolve("pursuit_v1").read_text()
    with pytest.raises(ScenarioError, match="must differ from the pursuer"):
        loads(text.replace('evader = "evader"', 'evader = "pursuer"'))
    with pytest.raises(ScenarioError, match="capture_m"):
        loads(text.replace("capture_m = 0.4", "capture_m = 0.1"))  # inside the discs' touching distance


@pytest.fixture(scope="module")
def pursuit_steps():
    env = FormationEnv("pursuit_v1", make_config(action_mode="wrench"))

    def run(key):
        obs, state = env.reset(key)

        def body(state, k):
            _, state, rew, _, _, info = env.step(k, state, env.null_actions())
            return state, (rew, info["task_reward"], state.world.sliders.state[:, :2])

        return jax.lax.scan(body, state, jax.random.split(key, STEPS))

    final, (rew, task_rew, pos) = jax.device_get(jax.jit(run)(jax.random.PRNGKey(0)))
    return env, np.asarray(rew), np.asarray(task_rew), np.asarray(pos)


def test_pursuit_rewards_are_per_agent_and_zero_sum(pursuit_steps):
    env, _, task_rew, pos = pursuit_steps
    np.testing.assert_allclose(task_rew[:, PURSUER] + task_rew[:, EVADER], 0.0, atol=ZERO_SUM_TOL)
    d = np.linalg.norm(pos[:, PURSUER] - pos[:, EVADER], axis=-1)
    flee = env.scenario.phases[0].criteria.flee_m
    np.testing.assert_allclose(task_rew[:, PURSUER], -d / flee, rtol=1e-4)  # far apart: no capture yet
    assert np.all(task_rew[:, EVADER] > 0.0)


def test_pursuit_reference_chases_and_flees():
    from formation.tasks import pursuit

    s = load("pursuit_v1")
    c = s.phases[0].criteria
    from formation.scenario import sample

    wp, ws, _ = sample(s, jax.random.PRNGKey(1))
    ctx = pursuit.reference(c, pursuit.init(c, wp, ws), wp, ws, jnp.asarray(0.0))
    p, e = np.asarray(ws.sliders.state[PURSUER, :2]), np.asarray(ws.sliders.state[EVADER, :2])
    np.testing.assert_allclose(np.asarray(ctx.ref_pose[PURSUER, :2]), e, atol=1e-6)
    flee = np.asarray(ctx.ref_pose[EVADER, :2])
    assert np.linalg.norm(flee - p) > np.linalg.norm(e - p)  # away from the pursuer
    assert np.all(flee >= c.margin_m - 1e-6) and np.all(flee <= np.asarray(c.table_size_m) - c.margin_m + 1e-6)


def test_grid16_has_sixteen_sliders():
    s = load("grid16_v1")
    assert s.n_agents == 16 and len(set(s.agent_names)) == 16


@pytest.mark.slow
def test_grid16_steps_in_the_env():
    env = FormationEnv("grid16_v1", make_config(action_mode="wrench"))
    obs, state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    obs, state, rew, term, trunc, info = jax.jit(env.step)(jax.random.PRNGKey(1), state, env.null_actions())
    assert obs.shape == (16, env.obs_size) and rew.shape == (16,)
    assert np.all(np.isfinite(np.asarray(obs))) and np.all(np.isfinite(np.asarray(rew)))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pursuit_v1", "grid16_v1"])
def test_classical_controllers_fly(name):
    from formation.rollout import run_batch

    out = run_batch(load(name), jax.random.split(jax.random.PRNGKey(5), 4))
    assert np.all(np.isfinite(np.asarray(out["air_used_kg"])))
    assert np.asarray(out["air_used_kg"]).shape == (4, load(name).n_agents)
