"""Runs the isolated tiers in child pytests, so the README's one test command
covers them (``tests/conftest.py``): the files that load torch (SB3, the SB3
vector env, TorchRL) and the tests that import Ray in the test process, each
tier in a process of its own, away from the workers that compile the rest.

A tier whose packages are not installed (the plain ``[test]`` extra) is skipped
inside its child, which then passes with skips."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tiers import ISOLATED, RAY_FILES, TORCH_FILES

ROOT = Path(__file__).resolve().parents[1]
#: Wall-clock limit of a child, s (a few compiles and a short PPO on a loaded machine).
CHILD_TIMEOUT_S = 1800
TIERS = {"torch": (TORCH_FILES, None), "ray": (RAY_FILES, "ray")}


def _run_tier(tier: str, slow: bool) -> None:
    files, marker = TIERS[tier]
    select = " and ".join(m for m in (marker, "slow" if slow else "not slow") if m)
    env = dict(os.environ, FORMATION_TEST_ISOLATED=tier)
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", *(f"tests/{f}" for f in files), "-q", "-p", "no:cacheprovider", "-n", "0", "-m", select],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=CHILD_TIMEOUT_S,
    )
    tail = (proc.stdout + proc.stderr)[-6000:]
    # 5: nothing selected (a tier with no slow test); anything else but 0 is a failure.
    assert proc.returncode in (0, 5), f"{tier} tier ({select}) failed:\n{tail}"


@pytest.mark.skipif(ISOLATED != "", reason="this is an isolated tier's own process")
@pytest.mark.parametrize("tier", sorted(TIERS))
def test_isolated_tier_passes(tier):
    _run_tier(tier, slow=False)


@pytest.mark.slow
@pytest.mark.skipif(ISOLATED != "", reason="this is an isolated tier's own process")
@pytest.mark.parametrize("tier", sorted(TIERS))
def test_isolated_tier_slow_tests_pass(tier):
    _run_tier(tier, slow=True)
