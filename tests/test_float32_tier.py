"""Runs the float32 tier (``tests/float32/``, x64 off) in a child pytest, so the
README's one test command covers both precisions (``tests/conftest.py``)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Wall-clock limit of the child, s (a handful of compiles on a loaded machine).
CHILD_TIMEOUT_S = 1800


@pytest.mark.skipif(os.environ.get("FORMATION_TEST_X64", "1") == "0", reason="this is the float32 tier's own process")
def test_float32_tier_passes():
    env = dict(os.environ, FORMATION_TEST_X64="0")
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "tests/float32", "-q", "-p", "no:cacheprovider", "-n", "0"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=CHILD_TIMEOUT_S,
    )
    tail = (proc.stdout + proc.stderr)[-6000:]
    assert proc.returncode == 0, f"float32 tier failed:\n{tail}"
    assert " passed" in proc.stdout and " skipped" not in proc.stdout.splitlines()[-1], tail
