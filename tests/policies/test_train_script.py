"""``policies/train_ippo.py``'s learning curve goes on from the actor a run
started from (``--init-actor``): one curve over the stages."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[2] / "policies" / "train_ippo.py"


def _script():
    spec = importlib.util.spec_from_file_location("train_ippo_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_history_continues_the_first_stage():
    first = {"env_steps": np.array([2048.0, 4096.0]), "wall_s": np.array([10.0, 20.0]), "air_used_g": np.array([30.0, 20.0]),
             "eval_trained_return": np.zeros(64)}
    second = {"env_steps": np.array([2048.0]), "wall_s": np.array([5.0]), "air_used_g": np.array([9.0])}
    out = _script().continue_history(first, second)
    np.testing.assert_array_equal(out["env_steps"], [2048.0, 4096.0, 6144.0])
    np.testing.assert_array_equal(out["wall_s"], [10.0, 20.0, 25.0])
    np.testing.assert_array_equal(out["air_used_g"], [30.0, 20.0, 9.0])
    np.testing.assert_array_equal(out["stage_env_steps"], [0.0, 4096.0])
    assert "eval_trained_return" not in out  # evaluations are the new run's own
    third = _script().continue_history(out, {"env_steps": np.array([2048.0]), "wall_s": np.array([1.0]), "air_used_g": np.array([8.0])})
    np.testing.assert_array_equal(third["stage_env_steps"], [0.0, 4096.0, 6144.0])
