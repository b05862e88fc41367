"""``policies/train_sb3.py``: Stable-Baselines3 PPO through the batched vector
env and through SuperSuit's parameter-sharing vectorization of the PettingZoo
env (a few hundred steps each; skipped without SB3), logging returns."""

from __future__ import annotations

import importlib.util
import sys
import tempfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(
    any(importlib.util.find_spec(m) is None for m in ("stable_baselines3", "supersuit", "torch")),
    reason="needs stable-baselines3, supersuit and torch",
)


@pytest.mark.parametrize("vec", ["formation", pytest.param("supersuit", marks=pytest.mark.slow)])  # the old path: slow tier
def test_sb3_smoke(tmp_path, capsys, monkeypatch, vec):
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from policies.train_sb3 import main

    scratch = tmp_path / "tmp"  # the temporary directory SB3 would leave an SB3-<date> folder in
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    out = tmp_path / "sb3.npz"
    # 2 envs x 64 steps x 3 rollouts: goto_v1's 60-step episodes end, so VecMonitor logs returns.
    assert main(["--vec", vec, "--envs", "2", "--timesteps", "384", "--n-steps", "64", "--out", str(out)]) == 0
    assert out.is_file()
    log = capsys.readouterr().out
    assert "ep_rew_mean" in log and "mean return" in log
    for name in ("air_used_g", "contacts", "edge_hits"):  # the costs, per episode, in every training log
        assert name in log, name
    # SB3 left an empty SB3-<date> folder there at every learn (torch's own cache may appear: not ours)
    assert not list(scratch.glob("SB3-*"))
