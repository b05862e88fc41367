"""The reward's air and contact terms (``formation/env/costs.py``): the
per-step quantities add up to the world's own counters (contact and edge
events), the impact speed is the closing speed of the contact, and the reward
is minus their price when the task terms are weighted 0."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from env_case import fly_fixed, scripted

from formation.env.costs import COST_KEYS, price

#: ``a`` and ``b`` close head-on at 0.3 + 0.3 m/s; ``c`` drifts into the right
#: bumper at 0.3 m/s; nobody fires (duty 0): only the bearings draw air.
BUMP_TOML = """
name = "bump_v1"
duration_s = 8.0
[table]
edge = "bumper"
[[agents]]
name = "a"
position_m = [1.0, 1.0]
velocity_m_s = [0.3, 0.0]
[[agents]]
name = "b"
position_m = [2.0, 1.0]
velocity_m_s = [-0.3, 0.0]
[[agents]]
name = "c"
position_m = [3.5, 3.0]
velocity_m_s = [0.3, 0.0]
[[phases]]
task = "fly"
duration_s = 100.0
"""
A, B, C = 0, 1, 2
STEPS = 16
#: The closing speeds above, m/s.
PAIR_SPEED_M_S, EDGE_SPEED_M_S = 0.6, 0.3
#: Friction and tilt slow the discs a little before they meet (m/s).
SPEED_TOL_M_S = 0.03
#: float32 sums of a few values.
SUM_TOL = 1e-5
#: Only the cost terms are weighted: the reward is exactly minus their price.
COSTS_ONLY = dict(task=0.0, progress=0.0, success_bonus=0.0, failure_penalty=0.0, agent_failure_penalty=0.0)


@pytest.fixture(scope="module")
def bump():
    env = scripted(BUMP_TOML, "bump", **COSTS_ONLY)
    key = jax.random.PRNGKey(0)
    keep = lambda obs, state, rew, term, trunc, info: (rew, {k: info[k] for k in COST_KEYS})  # noqa: E731
    _, final, (rew, costs) = fly_fixed(env, jnp.zeros((3, env.n_thrusters)), jax.random.split(key, STEPS), keep, key=key)
    return env, final, np.asarray(rew), {k: np.asarray(v) for k, v in costs.items()}


def test_costs_add_up_to_the_world_counters(bump):
    env, final, _, c = bump
    np.testing.assert_allclose(c["contacts"].sum(axis=0), np.asarray(final.world.contact_event_count), atol=SUM_TOL)
    np.testing.assert_allclose(c["edge_hits"].sum(axis=0), np.asarray(final.world.edge_event_count), atol=SUM_TOL)
    np.testing.assert_allclose(c["air_used_g"].sum(axis=0), 1000.0 * np.asarray(final.world.air_used_kg), rtol=1e-5)
    # One head-on bump and one bumper touch: one event each (not one per substep of contact).
    assert c["contacts"][:, A].sum() == 1 and c["contacts"][:, B].sum() == 1 and c["contacts"][:, C].sum() == 0
    assert c["edge_hits"][:, C].sum() == 1 and c["edge_hits"][:, A].sum() == 0
    assert all(np.all(c[k] >= 0.0) for k in COST_KEYS)


def test_impact_speed_is_the_closing_speed(bump):
    _, _, _, c = bump
    hit_ab = np.flatnonzero(c["contacts"][:, A])[0]
    hit_c = np.flatnonzero(c["edge_hits"][:, C])[0]
    assert abs(c["impact_speed_m_s"][hit_ab, A] - PAIR_SPEED_M_S) < SPEED_TOL_M_S
    assert abs(c["impact_speed_m_s"][hit_ab, B] - PAIR_SPEED_M_S) < SPEED_TOL_M_S
    assert abs(c["impact_speed_m_s"][hit_c, C] - EDGE_SPEED_M_S) < SPEED_TOL_M_S
    # No contact, no impact: before the first contact of each, zero.
    assert np.all(c["impact_speed_m_s"][:hit_ab, A] == 0.0) and np.all(c["impact_speed_m_s"][:hit_c, C] == 0.0)


def test_reward_is_minus_the_price(bump):
    env, _, rew, c = bump
    w = env.config.reward
    expected = -np.asarray(price(w, {k: jnp.asarray(v) for k, v in c.items()}))
    np.testing.assert_allclose(rew, expected, rtol=1e-5, atol=1e-6)
    # Contact is priced: the bumping steps cost more than floating does.
    hit_ab = np.flatnonzero(c["contacts"][:, A])[0]
    assert rew[hit_ab, A] < rew[0, A] - w.contact_cost
