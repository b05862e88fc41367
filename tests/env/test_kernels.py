"""The adapter's device-call layout (``formation/env/kernels.py``): the command
vector the host fills is the one the kernel reads, the env parameters survive
their packing, and the outputs split back as the adapter hands them out.
Eager and host-side only: nothing here compiles a step, but for the slow
tier's check that the adapter's substep blocks fly the functional env."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from env_case import SMALL

from formation.env import FormationEnv, make_config
from formation.env.kernels import (
    AGENT_INFO,
    COMMON_INFO,
    Command,
    host_key,
    host_outputs,
    pack_params,
    params_packer,
    unflatten_outputs,
)
from formation.env.params import as_params, host_params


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


def test_host_key_is_prngkey():
    for seed in (0, 1, 11, 12_345, 2**31 - 1):
        key = host_key(seed)
        assert isinstance(key, np.ndarray) and key.dtype == np.uint32
        np.testing.assert_array_equal(key, np.asarray(jax.random.PRNGKey(seed)))
    assert not isinstance(host_key(2**31), np.ndarray)  # beyond the host rule: JAX's own


@pytest.mark.parametrize("params", [None, {"air_cost_per_g": 2.5, "initial_dispersion": 0.0}])
def test_host_params_equal_as_params(params):
    config = make_config(action_mode="duty")
    host, device = host_params(config, params), as_params(config, params)
    assert jax.tree.structure(host) == jax.tree.structure(device)
    for (path, h), d in zip(jax.tree_util.tree_leaves_with_path(host), jax.tree.leaves(device)):
        assert isinstance(h, np.ndarray) and h.dtype == d.dtype and h.shape == d.shape == (), jax.tree_util.keystr(path)
        np.testing.assert_array_equal(h, np.asarray(d), err_msg=jax.tree_util.keystr(path))
    with pytest.raises(ValueError, match="unknown env parameters"):
        host_params(config, {"air_cost": 1.0})


def test_first_step_worker_of_another_process_is_not_waited_for(monkeypatch):
    """A forked child inherits the registry but not the parent's worker thread."""
    import os
    from concurrent.futures import Future

    from formation.env import kernels

    step_fn = jax.jit(lambda x: x)
    monkeypatch.setitem(kernels._READYING, step_fn, (os.getpid() + 1, Future()))  # never done
    assert kernels._pending(step_fn) is None


def test_outputs_split_by_agent():
    a, d = 2, 5
    obs = np.arange(a * d, dtype=np.float32)
    per_agent = [np.array([0.5, -1.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0])] + [np.array([k + 0.25, k + 0.75]) for k in range(len(AGENT_INFO))]
    common = np.array([2, 1, 0, 1, 3], np.float32)[: len(COMMON_INFO)]
    flat = np.concatenate([obs, *per_agent, common]).astype(np.float32)
    o, rew, term, trunc, info, com = unflatten_outputs(flat, a, d)
    np.testing.assert_array_equal(o, obs.reshape(a, d))
    # The step's output in pieces (observation blocks, then the rest) joins to the same vector.
    np.testing.assert_array_equal(host_outputs((flat[:d], flat[d : a * d], flat[a * d :])), flat)
    np.testing.assert_array_equal(host_outputs(flat), flat)
    assert rew == [0.5, -1.0] and term == [True, False] and trunc == [False, True]
    assert info == {k: [k_i + 0.25, k_i + 0.75] for k_i, k in enumerate(AGENT_INFO)}
    assert com == {"phase": 2, "phase_succeeded": True, "phase_failed": False, "success": True, "failure": 3}


def test_substep_blocks_fit_the_sequential_buffer():
    """The adapter's step runs the substeps in blocks (all ``S`` in one block
    included) whose ``(chunk, A)`` rows fit XLA:CPU's sequential-execution
    limit, each building its own rows of the valve pattern, wherever the
    body's ``(A, A)`` pairs fit; else 0 (the whole pattern, one loop). Its
    packed state is split into buffers of at most that size, and the
    observation rows come in blocks that fit it where the whole output
    vector does not (host-side: no compile)."""
    from formation.env.kernels import SEQUENTIAL_BUFFER_BYTES, obs_groups, output_size, substep_chunk
    from formation.env.packing import Packer

    for name in ("goto_v1", "docking_v1", "rendezvous_v1", "grid16_v1"):
        core = FormationEnv(name, make_config())
        example = jax.eval_shape(core.reset, jax.random.PRNGKey(0))[1]
        wp = example.world_params
        s, a = wp.slider.timing.substeps_per_control, wp.n_agents
        row = a * np.dtype(wp.dtype).itemsize
        chunk = substep_chunk(wp)
        if a * row > SEQUENTIAL_BUFFER_BYTES:
            assert chunk == 0, name
        else:
            assert 0 < chunk <= s and s % chunk == 0 and chunk * row <= SEQUENTIAL_BUFFER_BYTES, name
            assert not any(s % c == 0 and c * row <= SEQUENTIAL_BUFFER_BYTES for c in range(chunk + 1, s + 1)), name
        if np.dtype(wp.dtype) == np.float32:
            # 4 agents: 50 x 4 float32 rows are 800 bytes, 25 x 4 are 400; 1-2 agents: one block.
            assert chunk == {"goto_v1": 50, "docking_v1": 50, "rendezvous_v1": 25, "grid16_v1": 0}[name], name
        limit = SEQUENTIAL_BUFFER_BYTES
        groups = obs_groups(core)
        if 4 * output_size(core) <= limit:
            assert groups == 1, name
        else:
            per = -(-a // groups)
            assert 4 * per * core.obs_size <= limit and 4 * (output_size(core) - a * core.obs_size) <= limit, name
            if groups > 1:
                assert 4 * -(-a // (groups - 1)) * core.obs_size > limit, name  # as few blocks as fit
        assert groups == {"goto_v1": 1, "docking_v1": 1, "rendezvous_v1": 2}.get(name, groups), name
        packer = Packer(example, limit)
        sizes = {}
        for (b, start, n), dtype in zip(packer.slots, packer.dtypes):
            assert packer.buffer_kinds[b] == str(dtype), name
            sizes[b] = max(sizes.get(b, 0), start + n)
        largest = max(math.prod(sh) * d.itemsize for sh, d in zip(packer.shapes, packer.dtypes))
        assert all(n * np.dtype(packer.buffer_kinds[b]).itemsize <= max(limit, largest) for b, n in sizes.items()), name


def test_packer_layout_unchanged_without_a_limit():
    """Without ``max_bytes`` the packed layout is one buffer per dtype, the
    leaves in tree order (the layout every earlier adapter used); with one,
    no leaf is split and each buffer stays within it (host-side)."""
    from formation.env.packing import Packer

    tree = {"a": np.zeros((3, 4), np.float32), "b": np.zeros(5, np.int32), "c": np.zeros(200, np.float32), "d": np.zeros((2,), np.float32)}
    whole = Packer(tree)
    assert whole.buffer_kinds == ["float32", "int32"]
    assert whole.slots == [(0, 0, 12), (1, 0, 5), (0, 12, 200), (0, 212, 2)]
    split = Packer(tree, 512)
    assert split.buffer_kinds == ["float32", "float32", "int32"]
    assert split.slots == [(0, 0, 12), (2, 0, 5), (1, 0, 200), (0, 12, 2)]
    back = split.unpack(tuple(np.arange(n, dtype=k) for n, k in ((14, np.float32), (200, np.float32), (5, np.int32))))
    np.testing.assert_array_equal(back["d"], [12.0, 13.0])
    np.testing.assert_array_equal(back["c"], np.arange(200, dtype=np.float32))


@pytest.mark.slow  # compiles the functional env's rendezvous_v1 step beside the adapter's
def test_adapter_in_substep_blocks_flies_the_functional_env():
    """rendezvous_v1 (4 agents): the adapter's step runs the substeps in blocks
    (:func:`formation.env.kernels.substep_chunk`), the functional env in one
    loop; for the same keys and wrench actions both fly the same trajectory
    (the tolerance of ``test_determinism``'s single-slider comparison)."""
    from env_case import MULTI, adapter

    from formation.env.kernels import substep_chunk

    env = adapter(MULTI, "wrench")
    fenv = FormationEnv(MULTI, make_config(action_mode="wrench"))
    step = jax.jit(fenv.step)
    k = jax.random.PRNGKey(3)
    k, use = jax.random.split(k)
    obs_f, state = jax.jit(fenv.reset)(use)
    assert substep_chunk(state.world_params) == 25
    obs_a, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    names = env.possible_agents
    for _ in range(30):
        act = rng.uniform(-1, 1, (len(names), 3)).astype(np.float32)
        obs_a, rew_a, term_a, _, _ = env.step({a: act[i] for i, a in enumerate(names) if a in env.agents})
        k, use = jax.random.split(k)
        obs_f, state, rew_f, term_f, _, _ = step(use, state, jnp.where(np.asarray(state.done)[:, None], 0.0, act))
        for i, a in enumerate(names):
            if a in obs_a:
                np.testing.assert_allclose(obs_a[a], np.asarray(obs_f)[i], rtol=1e-5, atol=1e-5)
                np.testing.assert_allclose(rew_a[a], float(rew_f[i]), rtol=1e-5, atol=1e-5)
                assert term_a[a] == bool(term_f[i])
        if not env.agents:
            break


def _buffers_over(hlo_text: str, limit: int) -> list[str]:
    """Instructions of an optimized HLO module, outside fused computations,
    whose result (a tuple's parts each) is over ``limit`` bytes: what keeps
    XLA:CPU's thunk executor off the calling thread (tuples, their elements,
    bitcasts and constants are no thunk's buffers of their own)."""
    import re

    itemsize = {"f32": 4, "s32": 4, "u32": 4, "pred": 1, "f64": 8, "s64": 8, "u64": 8, "u8": 1, "s8": 1, "bf16": 2, "f16": 2}
    fused = set(re.findall(r"calls=%?([\w.\-]+)", hlo_text))
    over, current = [], None
    for line in hlo_text.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if head:
            current = head.group(1)
            continue
        inst = re.match(r"\s*(?:ROOT )?%?([\w.\-]+) = (.*?) ([\w\-]+)\(", line)
        if current is None or current in fused or not inst or inst.group(3) in ("tuple", "get-tuple-element", "bitcast", "constant"):
            continue
        for dtype, dims in re.findall(r"\b(f32|s32|u32|pred|f64|s64|u64|u8|s8|bf16|f16)\[([\d,]*)\]", inst.group(2)):
            if itemsize[dtype] * math.prod(int(d) for d in dims.split(",") if d) > limit:
                over.append(f"{current}: {inst.group(1)} {dtype}[{dims}]")
    return over


@pytest.mark.slow  # compiles the adapter's rendezvous_v1 and docking_v1 steps
@pytest.mark.parametrize("name", ["docking_v1", "rendezvous_v1"])
def test_adapter_step_runs_on_one_thread(name):
    """No computation of the adapter's step touches a buffer over
    :data:`~formation.env.kernels.SEQUENTIAL_BUFFER_BYTES` (XLA:CPU then runs
    the whole program on the calling thread, 1.3-1.5x less CPU a step than on
    its pool: docs/performance.md, "The PettingZoo step")."""
    from formation.env import parallel_env
    from formation.env.kernels import SEQUENTIAL_BUFFER_BYTES

    env = parallel_env(scenario=name, action_mode="wrench")
    env.reset(seed=0)
    text = env._step_fn.lower(env._key, env._state, env._empty_command, env._params_buffers).compile().as_text()
    assert _buffers_over(text, SEQUENTIAL_BUFFER_BYTES) == []
    # The check sees such buffers where they are: the packed state unsplit.
    assert _buffers_over(text, 64)
