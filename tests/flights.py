"""A shared flight for the tests of the control step and the env's rewards:
``goto_v1`` flown by ``pose_pd`` with its sensing and thrust noise removed,
once by the rollout and once by the functional env (float64), from the same
key (fixture ``goto_pd_flight`` in ``tests/conftest.py``).

The noise is removed so that the two key schedules (the rollout folds the step
into its flight key; the env splits each step's key) cannot make them differ;
the dispersion is kept (both sample the start from the same key).
"""

import dataclasses
import tomllib

import jax
import jax.numpy as jnp
import numpy as np

from formation import pipeline
from formation.env import FormationEnv, make_config
from formation.env.actions import wrench_reach
from formation.rollout import run_keys, run_one
from formation.scenario import SCENARIO_DIR, from_dict, sample

SEED, RUN = 7, 3


def noise_free_goto():
    raw = tomllib.loads((SCENARIO_DIR / "goto_v1.toml").read_text(encoding="utf-8"))
    raw["agents"][0]["controller"] = "pose_pd"
    raw["sensing"] = {
        "dropout": 0.0,
        "position_std_m": 0.0,
        "heading_std_deg": 0.0,
        "velocity_std_m_s": 0.0,
        "yaw_rate_std_deg_s": 0.0,
        "pressure_std_bar": 0.0,
        "neighbour_position_std_m": 0.0,
        "neighbour_heading_std_deg": 0.0,
        "neighbour_velocity_std_m_s": 0.0,
    }
    raw["disturbance"] = {"thrust_noise_std": 0.0}
    return from_dict(raw, source="goto_v1 (noise-free, pose_pd)")


def fly_env(env: FormationEnv, key):
    """Drive the env with the scenario's controllers through the pipeline's ``act_stateful``.

    Returns:
        ``(final state, per step: state before, state after, reward, terminations, truncations, info)``.
    """
    scenario, dtype = env.scenario, env.dtype
    _, _, run = sample(scenario, jax.random.split(key)[0], dtype=dtype)  # the env's reset draws the same run
    _, state = env.reset(key)

    def body(carry, k):
        state, cs = carry  # the controllers' state travels beside the env's (as in the rollout)
        obs, ctx = pipeline.perceive(scenario, state.world_params, state.world, state.timeline, key=k)
        wrench_n, cs = pipeline.act_stateful(scenario, run, obs, ctx, state.timeline, cs, dtype=dtype)
        actions = wrench_n / wrench_reach(state.world_params.slider.thrusters)
        _, new, rew, term, trunc, info = env.step(k, state, actions)
        return (new, cs), (state.replace(world_params=None), new.replace(world_params=None), rew, term, trunc, info)

    cs0 = pipeline.init_controller_state(scenario, run, dtype=dtype)
    (final, _), per_step = jax.lax.scan(body, (state, cs0), jax.random.split(key, env.max_steps))
    return final, per_step


@dataclasses.dataclass(frozen=True)
class Flight:
    scenario: object
    env: FormationEnv
    rollout: dict  # run_one(..., record=True) outputs
    final: object  # the env's final EnvState
    before: object  # EnvState per step, before it (world_params dropped)
    after: object  # EnvState per step, after it
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: dict


def fly() -> Flight:
    scenario = noise_free_goto()
    key = run_keys(SEED, RUN, 1)[0]
    out = run_one(scenario, key, record=True, dtype=jnp.float64)
    env = FormationEnv(scenario, make_config(action_mode="wrench", dtype="float64"))
    final, steps = jax.jit(fly_env, static_argnums=0)(env, key)
    before, after, rew, term, trunc, info = jax.device_get(steps)
    return Flight(scenario, env, out, final, before, after, np.asarray(rew), np.asarray(term), np.asarray(trunc),
                  {k: np.asarray(v) for k, v in info.items()})
