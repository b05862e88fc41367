"""formation.env.sync_dispatch: takes effect only before JAX starts, and the
adapter's trajectory is the same bits with either dispatch."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation.env import parallel_env, sync_dispatch

ROOT = Path(__file__).resolve().parents[2]

#: Run in a child: sync_dispatch before JAX starts, then a short goto_v1 trajectory's sha1.
CHILD = """
import jax
from formation.env import sync_dispatch
first = sync_dispatch()
assert jax.config.read("jax_cpu_enable_async_dispatch") is False
from tests.env.test_dispatch import trajectory_sha
print(first, sync_dispatch(), trajectory_sha())
"""


def trajectory_sha(steps: int = 30) -> str:
    """sha1 of a goto_v1 wrench trajectory (observations, rewards, flags) with fixed actions."""
    env = parallel_env(scenario="goto_v1", action_mode="wrench")
    obs, _ = env.reset(seed=5)
    h = hashlib.sha1()
    for t in range(steps):
        if not env.agents:
            obs, _ = env.reset()
        acts = {a: np.array([0.3, -0.2, 0.1 * (t % 5)], np.float32) for a in env.agents}
        obs, rew, term, trunc, _ = env.step(acts)
        for a in sorted(obs):
            h.update(obs[a].tobytes())
            h.update(repr((rew[a], term[a], trunc[a])).encode())
    return h.hexdigest()


def test_sync_dispatch_after_start_changes_nothing():
    import jax

    jax.devices()  # the backends are up in this process (no compile)
    before = jax.config.read("jax_cpu_enable_async_dispatch")
    assert sync_dispatch() is (not before)
    assert jax.config.read("jax_cpu_enable_async_dispatch") is before


@pytest.mark.slow
def test_sync_dispatch_same_trajectory():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    first, again, sha = out.stdout.split()[-3:]
    assert (first, again) == ("True", "True")
    assert sha == trajectory_sha()
