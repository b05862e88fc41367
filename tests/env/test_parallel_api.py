"""PettingZoo's own conformance tests for every bundled scenario and action mode
(``parallel_api_test``, ``parallel_seed_test``, ``api_test`` on
``parallel_to_aec``, ``max_cycles_test``, ``render_test``), plus the adapter's
own promises (spaces, agents leaving, registry).

Every test reuses the adapters of ``env_case`` (one compiled kernel per
scenario, shared by the three action modes); a test that needs fresh
instances builds them with :func:`env_case.fresh`, which costs no compile.
"""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test
from pettingzoo.utils.conversions import parallel_to_aec

from formation.env import env_names, register_pettingzoo
from env_case import MODES, SMALL, adapter, fresh

#: Steps of the conformance loops: enough to cross resets in goto_v1 (60 steps)
#: under max_cycles, short enough for the quick tier.
CYCLES = 30


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", env_names())
def test_parallel_api(name, mode):
    env = adapter(name, mode)
    # Short cycles: the test resets twice and loops num_cycles steps (it also sets env.max_cycles).
    parallel_api_test(env, num_cycles=CYCLES)
    env.max_cycles = None


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", env_names())
def test_parallel_seed(name, mode):
    # Two separate instances (the test's contract); max_cycles bounds the loop.
    parallel_seed_test(lambda: fresh(name, mode, max_cycles=CYCLES), num_cycles=CYCLES)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", env_names())
def test_aec_api(name, mode):
    """PettingZoo's AEC ``api_test`` on the ``parallel_to_aec`` conversion."""
    api_test(parallel_to_aec(fresh(name, mode, max_cycles=CYCLES)), num_cycles=CYCLES)


class _Module:
    """What ``max_cycles_test`` takes: a module with ``parallel_env`` and ``env`` (AEC)."""

    def __init__(self, name, mode):
        self.parallel_env = lambda **kw: fresh(name, mode, **kw)
        self.env = lambda **kw: parallel_to_aec(fresh(name, mode, **kw))


#: Scenarios whose episode random play ends before PettingZoo's 4 cycles, so
#: ``max_cycles_test`` (which assumes it lasts) does not apply: the chaser of
#: docking_low_air_v1 starts at 7 bar and grounds on the first all-valves step;
#: open_loop_ramp_v1 starts 5 cm from a drop edge. They get the same check
#: with actions that fire nothing (:func:`_idle_max_cycles`).
ENDS_EARLY = ("docking_low_air_v1", "open_loop_ramp_v1")
#: PettingZoo's max_cycles_test value.
MAX_CYCLES = 4


def _idle_max_cycles(name, mode):
    """``max_cycles_test``'s assertions under null actions: every agent is
    truncated at exactly ``MAX_CYCLES`` steps, in the parallel env and in its
    AEC conversion (each agent acts ``MAX_CYCLES`` times, plus its final ``None``)."""
    env = fresh(name, mode, max_cycles=MAX_CYCLES)
    null = env.fenv.null_actions()
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, term, trunc, _ = env.step({a: np.asarray(null[env._index[a]]) for a in env.agents})
        steps += 1
    assert steps == MAX_CYCLES and all(trunc.values()) and not any(term.values())
    aec = parallel_to_aec(fresh(name, mode, max_cycles=MAX_CYCLES))
    aec.reset(seed=0)
    counts = dict.fromkeys(aec.possible_agents, 0)
    for a in aec.agent_iter():
        counts[a] += 1
        done = aec.terminations[a] or aec.truncations[a]
        aec.step(None if done else np.asarray(null[aec.possible_agents.index(a)]))
    assert set(counts.values()) == {MAX_CYCLES + 1}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", env_names())
def test_max_cycles(name, mode):
    """``max_cycles`` truncates every agent at that step, in the parallel env
    and in its AEC conversion (PettingZoo's ``max_cycles_test``; see :data:`ENDS_EARLY`)."""
    if name in ENDS_EARLY:
        _idle_max_cycles(name, mode)
    else:
        max_cycles_test(_Module(name, mode))


@pytest.mark.parametrize("name", env_names())
def test_render(name, tmp_path):
    """PettingZoo's ``render_test`` (on the AEC conversion: it iterates agents)
    over both render modes; ``human`` writes the rerun stream to a file."""
    rrd = tmp_path / "live.rrd"
    render_test(lambda render_mode=None: parallel_to_aec(fresh(name, "motion", render_mode=render_mode, render_path=str(rrd))))
    assert rrd.is_file() and rrd.stat().st_size > 0


@pytest.mark.parametrize("mode", MODES)
def test_spaces_by_mode(mode):
    env = adapter(SMALL, mode)
    a = env.possible_agents[0]
    assert env.observation_space(a) is env.observation_space(a)
    assert env.observation_space(a).shape == (env.fenv.obs_size,)
    space = env.action_space(a)
    if mode == "motion":
        assert isinstance(space, spaces.Discrete) and space.n == 7
    else:
        assert isinstance(space, spaces.Box)
        assert space.shape == ((3,) if mode == "wrench" else (8,))


def test_agents_leave_when_episode_ends():
    env = adapter(SMALL, "wrench")
    obs, _ = env.reset(seed=3)
    n = 0
    while env.agents:
        obs, rew, term, trunc, info = env.step({a: np.zeros(3, np.float32) for a in env.agents})
        n += 1
        assert set(obs) == set(rew) == set(term) == set(trunc) == set(info)
    # goto_v1 lasts 60 control steps; idling never succeeds, so the agent is truncated.
    assert n == env.fenv.max_steps
    assert all(trunc.values()) and not any(term.values())


def test_pettingzoo_registry():
    import pettingzoo

    ids = register_pettingzoo()
    assert f"formation/{SMALL}" in ids
    env = pettingzoo.make("parallel", f"formation/{SMALL}", action_mode="motion")
    assert env.possible_agents == ["s1"]
    assert env.action_space("s1").n == 7
