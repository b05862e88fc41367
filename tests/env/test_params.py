"""Gymnax-style env parameters (``formation/env/params.py``): the defaults fly
exactly as the static configuration; a sweep over reward weights, dispersion
and noise scales runs through one compiled function (traces counted) and
changes what it should; ``vmap`` over a batch of parameters."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation.env import AutoReset, EnvParams, FormationEnv, make_config
from formation.env.params import default_params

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
