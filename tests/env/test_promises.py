"""Promises of the functional env (``formation/env/functional.py``) that the
other env tests do not reach: the reward is the documented sum of its terms;
terminations on grounding or loss are sticky; a phase that times out before
the episode's end terminates, one that times out at its last step truncates;
``AutoReset`` returns the stored start and the old episode's final
observation; the PettingZoo adapter flies as the functional env in the wrench
mode; the public API's shapes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from env_case import SMALL, adapter, fly_fixed, scripted

from formation import shapes
from formation.env import AutoReset
from formation.env.costs import COST_KEYS, price
from formation.env.autoreset import NEXT_START_TAG
from formation.tasks import Failure

#: Agreement of the documented reward formula with the env's reward (float64).
REWARD_TOL = 1e-9
#: Agreement of the adapter with the functional env (float32 kernels compiled apart).
ADAPTER_TOL = 1e-5

#: Three agents on a drop-edged table: ``pilot`` idles (the only participant
#: of a ``fly`` phase that times out at 10 s, half the episode), ``g`` fires
#: every valve from a nearly empty tank (grounds), ``l`` drifts off the right
#: edge (lost).
STICKY_TOML = """
name = "sticky_v1"
duration_s = 20.0
[table]
edge = "drop"
[[agents]]
name = "pilot"
position_m = [1.0, 1.0]
[[agents]]
name = "g"
position_m = [2.0, 2.0]
pressure_bar = 7.0
[[agents]]
name = "l"
position_m = [3.6, 3.0]
velocity_m_s = [0.6, 0.0]
[[phases]]
task = "fly"
agents = ["pilot"]
duration_s = 100.0
timeout_s = 10.0
"""
PILOT, G, L = 0, 1, 2
#: The phase's timeout is at 10 s: the step that ends there (0.5 s steps).
TIMEOUT_STEP = 19
STEPS = TIMEOUT_STEP + 3


@pytest.fixture(scope="module")
def sticky():
    env = AutoReset(scripted(STICKY_TOML, "sticky"))
    key = jax.random.PRNGKey(0)
    obs0, state = env.reset(key)
    keep = lambda obs, state, rew, term, trunc, info: (obs, rew, term, trunc, info, state.terminated, state.step)  # noqa: E731
    _, final, out = fly_fixed(env, jnp.zeros((3, 8)).at[G].set(1.0), jax.random.split(jax.random.PRNGKey(1), STEPS), keep, state=state)
    obs, rew, term, trunc, info, terminated, step = out
    return dict(env=env, key=key, obs0=obs0, final=final, obs=obs, rew=rew, term=term, trunc=trunc,
                info=info, terminated=terminated, step=step)


def test_reward_is_the_documented_sum_of_its_terms(goto_pd_flight):
    f = goto_pd_flight
    w = f.env.config.reward
    b, a, info = f.before, f.after, f.info
    p0, p1 = np.asarray(b.world.sliders.state)[..., :2], np.asarray(a.world.sliders.state)[..., :2]
    ref = np.asarray(b.ref_position_m)
    shown = (np.asarray(b.timeline.phase) < len(f.scenario.phases))[:, None]
    progress = np.linalg.norm(p0 - ref, axis=-1) - np.linalg.norm(p1 - ref, axis=-1)
    newly_failed = (np.asarray(a.world.sliders.grounded) & ~np.asarray(b.world.sliders.grounded)) | (
        np.asarray(a.world.lost) & ~np.asarray(b.world.lost)
    )
    expected = (
        w.task * info["task_reward"]
        + w.progress * np.where(shown, progress, 0.0)
        + w.success_bonus * info["phase_succeeded"][:, None]
        - w.failure_penalty * info["phase_failed"][:, None]
        - w.agent_failure_penalty * newly_failed
        - price(w, {k: info[k] for k in COST_KEYS})
    )
    expected = np.where(np.asarray(b.done), 0.0, expected)
    np.testing.assert_allclose(f.reward, expected, rtol=0, atol=REWARD_TOL)
    # The flight succeeds once: the bonus is paid at that step, and nothing after the end.
    won = np.flatnonzero(info["phase_succeeded"])
    assert won.size == 1 and f.reward[won[0], 0] > w.success_bonus - 1.0
    assert np.all(f.reward[won[0] + 1 :] == 0.0)
    np.testing.assert_allclose(np.asarray(f.final.episode_return), f.reward.sum(axis=0), rtol=0, atol=REWARD_TOL)


def test_terminations_on_grounding_and_loss_are_sticky(sticky):
    s = sticky
    over = int(np.flatnonzero(s["info"]["episode_done"])[0])
    term, terminated, rew, obs = s["term"][: over + 1], s["terminated"][:over], s["rew"][: over + 1], s["obs"][:over]
    grounded_at, lost_at = int(np.argmax(term[:, G])), int(np.argmax(term[:, L]))
    assert max(grounded_at, lost_at) < TIMEOUT_STEP  # each agent's own failure, before the phase ends
    assert s["terminated"][grounded_at, G] and s["terminated"][lost_at, L]
    # Reported once, then held: terminated agents command nothing, earn nothing, see nothing.
    assert np.all(term.sum(axis=0) == 1)
    assert np.all(np.diff(terminated.astype(int), axis=0) >= 0)
    assert np.all(terminated[grounded_at:, G]) and np.all(terminated[lost_at:, L])
    make = s["env"].config.reward.agent_failure_penalty
    assert rew[grounded_at, G] <= -make and rew[lost_at, L] <= -make
    assert np.all(rew[grounded_at + 1 :, G] == 0.0) and np.all(rew[lost_at + 1 :, L] == 0.0)
    assert np.all(obs[grounded_at + 1 :, G] == 0.0) and np.all(obs[lost_at + 1 :, L] == 0.0)
    assert not s["trunc"][: over + 1].any()


def test_phase_timeout_before_the_last_step_terminates(sticky):
    s = sticky
    info = s["info"]
    assert int(np.flatnonzero(info["episode_done"])[0]) == TIMEOUT_STEP < s["env"].max_steps - 1
    assert info["phase_failed"][TIMEOUT_STEP] and info["failure"][TIMEOUT_STEP] == Failure.TIMEOUT
    assert s["term"][TIMEOUT_STEP, PILOT] and not s["trunc"][TIMEOUT_STEP].any()


def test_phase_timeout_at_the_last_step_truncates():
    """goto_v1's phase times out when the episode ends: a time limit, not a verdict."""
    env = adapter(SMALL, "wrench")
    env.reset(seed=5)
    steps = 0
    while env.agents:
        _, _, term, trunc, info = env.step({a: np.zeros(3, np.float32) for a in env.agents})
        steps += 1
    assert steps == env.fenv.max_steps
    assert info["s1"]["phase_failed"] and info["s1"]["failure"] == Failure.TIMEOUT
    assert trunc["s1"] and not term["s1"]


def test_autoreset_returns_the_stored_start_and_the_final_observation(sticky):
    s = sticky
    env, over = s["env"], TIMEOUT_STEP
    info = s["info"]
    assert info["episode_done"].tolist() == [t == over for t in range(STEPS)]
    # The old episode's last observation: the pilot (done only now) still sees; the others' rows are zero.
    final = info["final_obs"][over]
    assert np.any(final[PILOT] != 0.0) and np.all(final[[G, L]] == 0.0)
    np.testing.assert_allclose(info["episode_return"][over], s["rew"][: over + 1].sum(axis=0), rtol=1e-5, atol=1e-5)
    # The new episode starts from the start drawn ahead at reset, selected with `where`.
    start_obs, start = env.env.reset(jax.random.fold_in(s["key"], NEXT_START_TAG))
    np.testing.assert_array_equal(s["obs"][over], np.asarray(start_obs))
    assert s["step"][over] == 0 and s["step"][over + 1] == 1
    assert not s["terminated"][over].any()


def test_autoreset_reset_is_the_env_reset_and_draws_the_next_start_ahead(small_env):
    env = AutoReset(small_env)
    key = jax.random.PRNGKey(3)
    obs, state = env.reset(key)
    obs_plain, _ = small_env.reset(key)
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(obs_plain))  # the first episode is unchanged
    next_obs, next_state = state.next_start
    assert next_state.next_start is None
    start = lambda st: np.asarray(st.world.sliders.state)  # noqa: E731
    assert not np.allclose(start(next_state), start(state))  # goto_v1's start is dispersed
    _, redrawn = env.resample(jax.random.PRNGKey(4), state).next_start
    assert not np.allclose(start(redrawn), start(next_state))


def test_adapter_flies_as_the_functional_env_in_wrench_mode(small_env):
    """The adapter's one kernel (``thrust_command`` with a traced mode) against
    ``FormationEnv.step`` (``magnitudes`` in the wrench mode), same keys and actions."""
    env = adapter(SMALL, "wrench")
    step = jax.jit(small_env.step)
    rng = np.random.default_rng(9)
    seed = 13
    obs_a, _ = env.reset(seed=seed)
    k, use = jax.random.split(jax.random.PRNGKey(seed))
    obs_f, state = small_env.reset(use)
    np.testing.assert_allclose(obs_a["s1"], np.asarray(obs_f)[0], rtol=ADAPTER_TOL, atol=ADAPTER_TOL)
    for _ in range(30):
        act = rng.uniform(-1.2, 1.2, (1, 3)).astype(np.float32)  # beyond [-1, 1]: both clip
        obs_a, rew_a, term_a, trunc_a, info_a = env.step({"s1": act[0]})
        k, use = jax.random.split(k)
        obs_f, state, rew_f, term_f, trunc_f, info_f = step(use, state, act)
        np.testing.assert_allclose(obs_a["s1"], np.asarray(obs_f)[0], rtol=ADAPTER_TOL, atol=ADAPTER_TOL)
        np.testing.assert_allclose(rew_a["s1"], float(rew_f[0]), rtol=ADAPTER_TOL, atol=ADAPTER_TOL)
        np.testing.assert_allclose(info_a["s1"]["air_used_kg"], float(info_f["air_used_kg"][0]), rtol=ADAPTER_TOL, atol=1e-9)
        assert term_a["s1"] == bool(term_f[0]) and trunc_a["s1"] == bool(trunc_f[0])
    # The public API's shapes (formation.shapes).
    assert isinstance(obs_f, shapes.Observations) and obs_f.shape == (1, small_env.obs_size)
    assert isinstance(rew_f, shapes.PerAgent) and isinstance(term_f, shapes.AgentFlags) and isinstance(trunc_f, shapes.AgentFlags)
    assert isinstance(jnp.asarray(act), shapes.Actions) and isinstance(state.world.sliders.state, shapes.SliderStates)
