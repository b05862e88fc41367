"""TorchRL's ``PettingZooWrapper`` over the adapter (the BenchMARL path),
against the real ``torchrl``: its own ``check_env_specs``, a rollout across an
episode's end in the continuous and the discrete mode, the global state in the
tensordict, and the leaving agents' mask."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torchrl", reason="needs torchrl (docs/env.md, Wrappers)")
from torchrl.envs.utils import check_env_specs  # noqa: E402

from env_case import MULTI  # noqa: E402
from formation.env.torchrl_env import GROUP, torchrl_env  # noqa: E402

#: Episode length of the rollouts (short: the auto-reset across an end is reached).
MAX_STEPS = 4
ROLLOUT = 2 * MAX_STEPS + 1


@pytest.mark.parametrize("mode", ["wrench", "motion"])
def test_check_env_specs_and_rollout(mode):
    env = torchrl_env(MULTI, action_mode=mode, max_steps=MAX_STEPS, seed=0)
    check_env_specs(env)
    n = len(env._env.possible_agents)
    td = env.rollout(ROLLOUT, break_when_any_done=False)
    obs = td[GROUP, "observation"].numpy()
    assert obs.shape == (ROLLOUT, n, env._env.fenv.obs_size)
    low, high = env._env.fenv.observation_bounds
    assert np.all(obs >= low) and np.all(obs <= high)
    state = td["state"].numpy()
    assert state.shape == (ROLLOUT, env._env.fenv.state_size)
    done = td["next", GROUP, "done"].numpy()[..., 0]
    assert done[MAX_STEPS - 1].all() and not done[MAX_STEPS].any()  # truncated, then reset
    reward = td["next", GROUP, "reward"].numpy()
    assert reward.shape == (ROLLOUT, n, 1) and np.all(np.isfinite(reward))
    if mode == "motion":
        assert td[GROUP, "action"].dtype.is_floating_point is False
    assert td[GROUP, "mask"].numpy().all()  # nobody left early in these short episodes
