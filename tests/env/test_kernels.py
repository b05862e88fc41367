"""The adapter's device-call layout (``formation/env/kernels.py``): the command
vector the host fills is the one the kernel reads, the env parameters survive
their packing, and the outputs split back as the adapter hands them out.
Eager and host-side only: nothing here compiles a step."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from env_case import SMALL

from formation.env import FormationEnv, make_config
from formation.env.kernels import (
    AGENT_INFO,
    COMMON_INFO,
    Command,
    pack_params,
    params_packer,
    unflatten_outputs,
)


def test_command_rows_are_what_the_kernel_splits():
    layout = Command(n_agents=3, n_thrusters=8)
    for use_wrench in (True, False):
        cmd = layout.empty(use_wrench)
        wrench, duty = layout.rows(cmd)
        wrench[:] = np.arange(9, dtype=np.float32).reshape(3, 3)
        duty[1] = np.linspace(0.0, 1.0, 8, dtype=np.float32)
        w, d, flag = layout.split(jnp.asarray(cmd))
        np.testing.assert_array_equal(np.asarray(w), wrench)
        np.testing.assert_array_equal(np.asarray(d), duty)
        assert bool(flag) is use_wrench
        assert cmd.size == layout.size == 3 * (3 + 8) + 1


def test_params_survive_their_packing():
    core = FormationEnv(SMALL, make_config(action_mode="duty"))
    params = core.default_params(air_cost_per_g=2.5, sensing_noise=0.5)
    back = params_packer(core).unpack(pack_params(core, params))
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(params), jax.tree.leaves(back)):
        assert np.asarray(a).dtype == np.asarray(b).dtype, jax.tree_util.keystr(path)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=jax.tree_util.keystr(path))


def test_outputs_split_by_agent():
    a, d = 2, 5
    obs = np.arange(a * d, dtype=np.float32)
    per_agent = [np.array([0.5, -1.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0])] + [np.array([k + 0.25, k + 0.75]) for k in range(len(AGENT_INFO))]
    common = np.array([2, 1, 0, 1, 3], np.float32)[: len(COMMON_INFO)]
    flat = np.concatenate([obs, *per_agent, common]).astype(np.float32)
    o, rew, term, trunc, info, com = unflatten_outputs(flat, a, d)
    np.testing.assert_array_equal(o, obs.reshape(a, d))
    assert rew == [0.5, -1.0] and term == [True, False] and trunc == [False, True]
    assert info == {k: [k_i + 0.25, k_i + 0.75] for k_i, k in enumerate(AGENT_INFO)}
    assert com == {"phase": 2, "phase_succeeded": True, "phase_failed": False, "success": True, "failure": 3}
