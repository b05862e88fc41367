"""The world step with its valve pattern built per block of substeps
(``WorldParams.substep_chunk > 0``, the PettingZoo adapter's programs) flies
the whole-step pattern's loop (``substep_chunk = 0``, batched rollouts and
sweeps): the same states, substep traces and valve fractions bit for bit in
the ``"pwm"`` actuation, with stuck valves from an onset inside a block, two
sliders in contact and the table's edges; the per-valve mean thrust (summed
block by block) to float32 rounding."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation.world import default_world_params, initial_world_state, step

F32 = jnp.float32
# The mean thrust is summed per block, then over the blocks: a different
# order of the same float32 sums (50 terms of at most 1 N).
THRUST_SUM_RTOL = 1e-6
# "average" actuation: the open fractions times the weights, fused apart
# from the loop in the block programs (contracted multiply-adds may differ).
AVERAGE_ATOL = 1e-6

STEP = jax.jit(step)


def _params(actuation: str, chunk: int):
    params = default_world_params(4, F32, trace_substeps=True, size_m=(2.0, 2.0))
    rng = np.random.default_rng(5)
    th = params.slider.thrusters.replace(
        stuck_open=jnp.asarray(rng.uniform(size=(4, 8)) < 0.1),
        stuck_closed=jnp.asarray(rng.uniform(size=(4, 8)) < 0.1),
        # 0.73 s: substep 23 of the second step, inside a block of 10 and of 25.
        fault_start_s=jnp.full((4, 8), 0.73, F32),
    )
    timing = dataclasses.replace(params.slider.timing, actuation=actuation)
    return params.replace(slider=params.slider.replace(thrusters=th, timing=timing), substep_chunk=chunk)


def _fly(params, n_steps: int = 4):
    # Two sliders close enough to touch, one heading for an edge.
    rows = np.array([[-0.3, 0.0, 0.0, 0.2, 0.0, 0.0], [0.08, 0.0, 0.5, -0.2, 0.0, 0.1], [0.6, 0.6, 1.0, 0.3, 0.3, 0.0], [-0.6, 0.5, -2.0, 0.0, 0.0, 0.5]])
    state = initial_world_state(params, jnp.asarray(rows, F32), 200.0)
    rng = np.random.default_rng(0)
    out = []
    for k in range(n_steps):
        command = jnp.asarray(rng.uniform(0.0, 0.8, (4, 8)) * (rng.uniform(size=(4, 8)) < 0.6), F32)
        state, events = STEP(params, state, command, key=jax.random.key(k))
        out.append((state, events))
    return out


@pytest.mark.slow  # compiles the world step six times
@pytest.mark.parametrize("actuation", ["pwm", "average"])
def test_valve_pattern_per_block_flies_the_whole_pattern(actuation):
    want = _fly(_params(actuation, 0))
    assert sum(int(np.sum(ev.pair_contact_events)) for _, ev in want) > 0  # the contact path ran
    for chunk in (10, 25, 50) if actuation == "pwm" else (25,):
        got = _fly(_params(actuation, chunk))
        for (ws, we), (gs, ge) in zip(want, got):
            thrust_w, thrust_g = we.thrust_mean_n, ge.thrust_mean_n
            we, ge = we.replace(thrust_mean_n=None), ge.replace(thrust_mean_n=None)
            np.testing.assert_allclose(np.asarray(thrust_g), np.asarray(thrust_w), rtol=THRUST_SUM_RTOL, atol=1e-7)
            for a, b in zip(jax.tree.leaves((ws, we)), jax.tree.leaves((gs, ge))):
                if actuation == "pwm":
                    np.testing.assert_array_equal(np.asarray(b), np.asarray(a), err_msg=f"chunk {chunk}")
                else:
                    np.testing.assert_allclose(np.asarray(b, float), np.asarray(a, float), rtol=1e-5, atol=AVERAGE_ATOL)
