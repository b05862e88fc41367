"""Gradients with respect to commands and policy parameters through the smooth
actuation (``Timing(actuation="average")``, docs/model.md), over a closed-loop
rollout of the world, against central finite differences in float64.

The policy's thrusts stay strictly inside ``(0, T_max)`` (a sigmoid), so the
duty's clip never switches: the active set does not change.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from formation.params import Timing, default_params
from formation.world import default_world_params, initial_world_state, step

GRAD_RTOL = 1e-5  # issue 16: relative, where the active set does not change
FD_STEP = 1e-5  # on parameters of order 0.1 .. 1
N_STEPS = 4
TARGET = np.array([2.3, 1.8, 0.2])

RNG = np.random.default_rng(7)
#: Policy parameters to differentiate at (NumPy: nothing runs on JAX at collection).
POLICY0 = {"w": 0.3 * RNG.standard_normal((8, 6)), "b": 0.2 * RNG.standard_normal(8)}


@functools.cache
def world0():
    """One slider's world and its start, built on first use, not at collection
    (every xdist worker collects every file, and these eager ops compiled 57
    small programs in each: docs/performance.md, "The test suite"). Concrete
    even when first asked for inside a trace (cached, so never a tracer)."""
    with jax.ensure_compile_time_eval():
        params = default_world_params(1, jnp.float64, slider=default_params(jnp.float64, timing=Timing(actuation="average")), thrust_noise_std=0.0)
        return params, initial_world_state(params, jnp.array([[2.0, 2.0, 0.0, 0.02, 0.0, 0.0]]), 200.0)


def policy(theta, state):
    """A linear feedback on the pose error and velocity, squashed into (0, T_max)."""
    err = jnp.concatenate([state[:3] - TARGET, state[3:]])
    return 0.7 * jax.nn.sigmoid(theta["w"] @ err + theta["b"])


def closed_loop_loss(theta):
    params, state0 = world0()

    def body(ws, _):
        m = policy(theta, ws.sliders.state[0])
        ws, _ = step(params, ws, m[None], key=jax.random.PRNGKey(0))
        return ws, None

    ws, _ = jax.lax.scan(body, state0, None, length=N_STEPS)
    s = ws.sliders.state[0]
    return jnp.sum((s[:3] - TARGET) ** 2) + jnp.sum(s[3:] ** 2)


def open_loop_loss(commands):
    params, state0 = world0()

    def body(ws, m):
        ws, _ = step(params, ws, m[None], key=jax.random.PRNGKey(0))
        return ws, None

    ws, _ = jax.lax.scan(body, state0, commands)
    return jnp.sum((ws.sliders.state[0, :3] - TARGET) ** 2)


def _fd_check(loss, x0):
    flat, unravel = ravel_pytree(x0)
    f = jax.jit(lambda x: loss(unravel(x)))
    grad = np.asarray(jax.jit(jax.grad(f))(flat))
    eye = jnp.eye(flat.size) * FD_STEP
    fd = np.asarray((jax.vmap(lambda e: f(flat + e))(eye) - jax.vmap(lambda e: f(flat - e))(eye)) / (2 * FD_STEP))
    assert np.max(np.abs(fd)) > 0
    err = np.max(np.abs(grad - fd)) / np.max(np.abs(fd))
    assert err < GRAD_RTOL, f"relative error {err:.2e}"


# Slow tier: a closed-loop gradient through the world (one of the quick tier's
# largest compiles); the open-loop command gradient below stays quick.
@pytest.mark.slow
def test_policy_parameter_gradient_matches_finite_differences():
    _fd_check(closed_loop_loss, POLICY0)


def test_open_loop_command_gradient_matches_finite_differences():
    commands = jnp.asarray(RNG.uniform(0.1, 0.6, (N_STEPS, 8)))
    _fd_check(open_loop_loss, commands)
