"""The trained actors shipped in ``policies/trained/`` load by name as the
``trained`` policy of their scenario, fit its env, and (slow) fly it about as
well as their recorded 200-run evaluation says."""

from __future__ import annotations

import json
import tomllib


import numpy as np
import pytest

from formation.controllers import weights
from formation.controllers.trained import TRAINED_DIR, resolve
from formation.env import FormationEnv
from formation.scenario import from_dict, resolve as resolve_scenario

SHIPPED = ("rendezvous_v1", "docking_v1", "formation_v1")
#: Runs of the slow check, and how far below the recorded 200-run success rate
#: their success may fall (a 16-run binomial's spread at 80-100 % is ~0.1).
RUNS, SUCCESS_MARGIN = 16, 0.25


def _with_trained(name: str):
    raw = tomllib.loads(resolve_scenario(name).read_text(encoding="utf-8"))
    for agent in raw["agents"]:
        agent["controller"] = {"policy": "trained", "gains": {"path": f"{name}_wrench.npz"}}
    raw["name"] = name.replace("_v1", "_trained_v1")
    return from_dict(raw, source=f"{name} flown by its shipped actor")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_actor_loads_by_name(name):
    path = resolve(f"{name}_wrench.npz")  # a bare file name finds policies/trained/
    actor, meta = weights.read(path)
    assert meta["action_mode"] == "wrench" and meta["scenario"] == name
    assert meta["obs_size"] == FormationEnv(name).obs_size == actor[0]["w"].shape[0]
    scenario = _with_trained(name)  # validates: the file loads and its mode fits the policy
    assert all(a.controller.policy == "trained" for a in scenario.agents)
    evaluation = json.loads((TRAINED_DIR / f"{name}_wrench_eval.json").read_text())
    assert evaluation["trained"]["runs"] == 200 and evaluation["classical"]["runs"] == 200


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_actor_flies_as_evaluated(name):
    from formation.rollout import run_batch, run_keys

    recorded = json.loads((TRAINED_DIR / f"{name}_wrench_eval.json").read_text())["trained"]
    out = run_batch(_with_trained(name), run_keys(7, 0, RUNS))
    assert np.mean(out["success"]) >= recorded["success"] - SUCCESS_MARGIN, (np.mean(out["success"]), recorded)
    assert np.all(np.isfinite(out["air_used_kg"]))

