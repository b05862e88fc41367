"""Per-agent failure as a scenario option (``agent_failure`` of a rendezvous
phase): under ``"team"`` one grounded participant fails the phase and ends the
episode for everyone; under ``"leave"`` it terminates alone (PettingZoo's
agent removal: ``terminations[a] = True``, gone from ``agents``), the
functional env keeps its shapes with the ``alive`` mask, and the others go on
and succeed."""

from __future__ import annotations

import numpy as np
import pytest

from env_case import fresh
from formation.scenario import ScenarioError, loads
from formation.tasks import Failure

#: ``a`` and ``b`` rest 0.4 m apart at the centre; ``g`` rests 1.3 m away on a
#: nearly empty tank and fires every valve, so it grounds within a few steps.
#: While ``g`` counts, the group's spread (about 0.9 m) is beyond the 0.45 m
#: radius; without it the two are already gathered and at rest.
TOML = """
name = "attrition_{mode}_v1"
duration_s = 30.0
[[agents]]
name = "a"
position_m = [1.8, 2.0]
[[agents]]
name = "b"
position_m = [2.2, 2.0]
[[agents]]
name = "g"
position_m = [3.0, 3.0]
pressure_bar = 7.0
[[phases]]
task = "rendezvous"
radius_m = 0.45
max_rel_speed_m_s = 0.05
hold_s = 2.0
agent_failure = "{mode}"
"""
#: Steps after g grounds for the others' 2 s hold (0.5 s steps), with margin.
HOLD_STEPS = 4 + 2


def _fly(mode):
    env = fresh(loads(TOML.format(mode=mode), source=f"attrition_{mode}"), "duty")
    env.reset(seed=0)
    fire = {"g": np.ones(8, np.float32)}
    rows = []
    while env.agents:
        live = list(env.agents)
        obs, rew, term, trunc, info = env.step({a: fire.get(a, np.zeros(8, np.float32)) for a in live})
        rows.append((live, term, trunc, info, np.asarray(env.env_state.done)))
    return env, rows


@pytest.fixture(scope="module")
def leave():
    return _fly("leave")


def test_team_mode_one_grounding_ends_the_episode():
    _, rows = _fly("team")
    live, term, trunc, info, _ = rows[-1]
    assert live == ["a", "b", "g"] and all(term.values())  # everyone at once
    assert info["a"]["phase_failed"] and info["a"]["failure"] == Failure.GROUNDED
    assert len(rows) < 20  # g grounded early: the episode did not run its 60 steps


def test_leave_mode_the_failed_agent_leaves_and_the_others_go_on(leave):
    env, rows = leave
    gone = next(t for t, (live, term, *_rest) in enumerate(rows) if term.get("g"))
    live, term, trunc, info, done = rows[gone]
    # PettingZoo's agent removal: g terminates alone, the others carry on.
    assert term == {"a": False, "b": False, "g": True} and not info["a"]["phase_failed"]
    assert rows[gone + 1][0] == ["a", "b"]
    # The functional env keeps (A,) shapes and marks who is done.
    assert done.tolist() == [False, False, True]
    # Then a and b, already gathered without g, hold and succeed.
    end_live, end_term, _, end_info, end_done = rows[-1]
    assert end_live == ["a", "b"] and all(end_term.values()) and end_info["a"]["success"]
    assert len(rows) - 1 - gone <= HOLD_STEPS and end_done.all()


def test_bad_agent_failure_mode_is_rejected():
    with pytest.raises(ScenarioError, match="agent_failure.*must be one of: team, leave"):
        loads(TOML.format(mode="scatter"))
