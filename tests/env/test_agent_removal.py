"""Per-agent failure as a scenario option (``agent_failure`` of a rendezvous
phase): under ``"team"`` one grounded participant fails the phase and ends the
episode for everyone; under ``"leave"`` it terminates alone (PettingZoo's
agent removal: ``terminations[a] = True``, gone from ``agents``), the
functional env keeps its shapes with the ``alive`` mask, and the others go on
and succeed."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from env_case import fresh, quiet_events
from formation.scenario import ScenarioError, loads
from formation.tasks import TASKS, Failure
from formation.world import default_world_params, initial_world_state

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


# --- agent_failure = "leave" in the other tasks (task-level: hand-made world
# states, no env compile) ------------------------------------------------------

#: Three sliders resting in a row, 0.6 m apart (float32, full tanks).
ROW = [[1.0, 2.0, 0, 0, 0, 0], [1.6, 2.0, 0, 0, 0, 0], [2.2, 2.0, 0, 0, 0, 0]]
AGENTS3 = "\n".join(f'[[agents]]\nname = "{n}"\nposition_m = [{x}, 2.0]' for n, x in (("a", 1.0), ("b", 1.6), ("c", 2.2)))


def _phase(phase: str):
    return loads(f'name = "leave_t_v1"\nduration_s = 10.0\n{AGENTS3}\n[[phases]]\n{phase}\n').phases[0]


def _grounded(*who):
    """World params and a state of ROW with the agents ``who`` grounded."""
    wp = default_world_params(3, jnp.float32)
    ws = initial_world_state(wp, jnp.asarray(ROW, jnp.float32), 200.0)
    return wp, ws.replace(sliders=ws.sliders.replace(grounded=jnp.asarray([i in who for i in range(3)])))


def _judge(phase: str, mode: str, *who, t=1.0):
    """``(failure code, metrics, success)`` of the phase's first step with ``who`` grounded."""
    ph = _phase(f'{phase}\nagent_failure = "{mode}"')
    wp, ws = _grounded(*who)
    task = TASKS[ph.task]
    _, r = task.step(ph.criteria, task.init(ph.criteria, wp, ws), wp, ws, quiet_events(ws), jnp.asarray(t))
    return int(r.failure), {k: float(v) for k, v in r.metrics.items()}, bool(r.success)


#: Formation slots: a and b on their slots; c's slot is 1 m from where it rests.
SLOTS = 'task = "formation"\ncentre_m = [1.3, 2.0]\nrms_limit_m = 0.05\noffsets_m = { a = [-0.3, 0.0], b = [0.3, 0.0], c = [1.9, 0.0] }'
LEADER = 'task = "formation"\nreference = "leader"\nleader = "a"\nrms_limit_m = 0.05\noffsets_m = { b = [0.6, 0.0], c = [1.2, 0.0] }'
DOCK = 'task = "docking"\nchaser = "a"\ntarget = "b"'
FLY = 'task = "fly"\nduration_s = 5.0'
#: Metric agreement of a slot error computed by hand (float32 world).
SLOT_TOL_M = 1e-5


def test_formation_leave_the_others_keep_their_slots():
    # Team: c grounded fails the phase; leave: c is dropped from the error, the
    # others are on their slots, so the formation holds without it.
    assert _judge(SLOTS, "team", 2)[0] == Failure.GROUNDED
    code, m, ok = _judge(SLOTS, "leave", 2)
    assert code == 0 and ok and m["rms_error_m"] == pytest.approx(0.0, abs=SLOT_TOL_M)
    _, m_all, _ = _judge(SLOTS, "leave")  # nobody left: c's 1 m error counts
    assert m_all["rms_error_m"] == pytest.approx(np.sqrt(1.0 / 3.0), abs=SLOT_TOL_M)
    assert _judge(SLOTS, "leave", 0, 1, 2)[0] == Failure.GROUNDED  # nobody left: the phase fails


def test_formation_leave_the_leader_carries_the_frame():
    assert _judge(LEADER, "leave", 2)[0] == 0  # a follower leaves
    assert _judge(LEADER, "leave", 0)[0] == Failure.GROUNDED  # the frame is gone
    assert _judge(LEADER, "leave", 1, 2)[0] == Failure.GROUNDED  # no follower left


def test_docking_leave_the_pair_fails_together():
    assert _judge(DOCK, "team", 2)[0] == Failure.GROUNDED  # a bystander fails the team
    assert _judge(DOCK, "leave", 2)[0] == 0  # ... or leaves
    assert _judge(DOCK, "leave", 0)[0] == Failure.GROUNDED  # the chaser: no dock
    assert _judge(DOCK, "leave", 1)[0] == Failure.GROUNDED  # the target: no dock


def test_fly_leave_per_agent():
    assert _judge(FLY, "team", 1)[0] == Failure.GROUNDED
    assert _judge(FLY, "leave", 1)[0] == 0
    code, _, ok = _judge(FLY, "leave", 1, t=5.0)
    assert code == 0 and ok  # the others flew the whole phase
    assert _judge(FLY, "leave", 0, 1, 2)[0] == Failure.GROUNDED
