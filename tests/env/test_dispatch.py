"""formation.env.sync_dispatch: takes effect only before JAX starts, the
PettingZoo adapter chooses it where JAX has not started (unless
``FORMATION_CPU_DISPATCH=async``), and the adapter's trajectory is the same
bits with either dispatch."""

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

#: Run in a child: the adapter built before any JAX work chooses synchronous
#: dispatch, then a short goto_v1 trajectory's sha1.
CHILD = """
import jax
from formation.env import parallel_env, sync_dispatch
parallel_env(scenario="goto_v1")
assert jax.config.read("jax_cpu_enable_async_dispatch") is False
from tests.env.test_dispatch import trajectory_sha
print(sync_dispatch(), trajectory_sha())
"""

#: Run in a child with FORMATION_CPU_DISPATCH=async: the adapter keeps JAX's default.
CHILD_ASYNC = """
import jax
from formation.env import parallel_env
parallel_env(scenario="goto_v1")
print(jax.config.read("jax_cpu_enable_async_dispatch"))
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


def test_bad_dispatch_choice_names_the_variable(monkeypatch):
    from formation.env import dispatch

    monkeypatch.setenv(dispatch.ENV_VAR, "threads")
    with pytest.raises(ValueError, match="FORMATION_CPU_DISPATCH='threads': expected one of sync, async"):
        dispatch.prefer_sync_for_envs()


def test_async_choice_leaves_jax_alone(monkeypatch):
    import jax

    from formation.env import dispatch

    def refuse():
        raise AssertionError("FORMATION_CPU_DISPATCH=async must not touch the dispatch")

    monkeypatch.setenv(dispatch.ENV_VAR, "async")
    monkeypatch.setattr(dispatch, "sync_dispatch", refuse)
    assert dispatch.prefer_sync_for_envs() is (not jax.config.read(dispatch.ASYNC_DISPATCH_OPTION))


def _child(code: str, **env_vars) -> str:
    env = {k: v for k, v in os.environ.items() if k != "FORMATION_CPU_DISPATCH"}
    env.update(PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), **env_vars)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


@pytest.mark.slow
def test_adapter_chooses_sync_dispatch_same_trajectory():
    again, sha = _child(CHILD).split()[-2:]
    assert again == "True"
    assert sha == trajectory_sha()  # this worker's JAX started first: asynchronous


@pytest.mark.slow
def test_async_choice_keeps_jax_default():
    assert _child(CHILD_ASYNC, FORMATION_CPU_DISPATCH="async").split()[-1] == "True"
