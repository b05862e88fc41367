"""The bundled trained actor flies goto_v1 as the ``trained`` policy through the
whole-episode runner (the way scenarios and sweeps name it)."""

from __future__ import annotations

import numpy as np
import pytest

from formation.controllers.trained import TRAINED, TRAINED_MOTION


@pytest.fixture
def registered():
    """The policies registry, which lists the trained policies by name."""
    from formation.controllers import POLICIES

    for p in (TRAINED, TRAINED_MOTION):
        assert POLICIES[p.name] is p
    return POLICIES


def _scenario_text(path: str) -> str:
    from formation.scenario import resolve as resolve_scenario

    text = resolve_scenario("goto_v1").read_text()
    text = text.replace('name = "goto_v1"', 'name = "goto_trained_v1"')
    # goto_v1's own controller (pose_pd) replaced by the trained one.
    return text.replace('controller = "pose_pd"', f'controller = {{ policy = "trained", gains = {{ path = "{path}" }} }}')


@pytest.mark.slow
def test_trained_policy_flies_goto(registered):
    import jax

    from formation.rollout import run_batch
    from formation.scenario import loads

    scenario = loads(_scenario_text("goto_v1_wrench.npz"))
    assert scenario.agents[0].controller.policy == "trained"
    out = run_batch(scenario, jax.random.split(jax.random.PRNGKey(3), 8))
    # Trained in the env's own loop, flown by the runner: it reaches and holds the goal.
    assert np.mean(out["success"]) >= 0.5, out["success"]


def test_wrong_mode_or_missing_file_is_rejected(registered):
    from formation.scenario import ScenarioError, loads

    with pytest.raises(ScenarioError, match="cannot load a trained policy"):
        loads(_scenario_text("no_such_file.npz"))
    text = _scenario_text("goto_v1_wrench.npz").replace('policy = "trained"', 'policy = "trained_motion"')
    with pytest.raises(ScenarioError, match="action mode"):
        loads(text)
