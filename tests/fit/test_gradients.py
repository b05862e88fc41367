"""Gradients of rollout losses with respect to the physical parameters, against
central finite differences in float64 (docs/fit.md, "Gradients").

The command pattern is fixed, so no parameter changes the active set (which
valves are open when, grounding, contacts): there the gradient is exact and
finite differences of step ``h`` agree to ``O(h^2)`` plus rounding.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from formation import air as air_model
from formation import slider as slider_model
from formation.fit.parameters import PARAMETERS, set_many
from formation.params import default_params
from formation.world import default_world_params, initial_world_state, step

GRAD_RTOL = 1e-5  # issue 16: relative, where the active set does not change
FD_REL_STEP = 1e-4  # of each parameter's typical size: O(h^2) and rounding both below 1e-7
N_STEPS = 2  # control steps of the rollout (1 s; a 7 bar tank holds little air)

RNG = np.random.default_rng(16)
# Every thruster fires at some duty in every step (so every thrust scale and
# misalignment matters); a fixed pattern: the PWM active set never changes.
MAGNITUDES_N = RNG.uniform(0.05, 0.15, (N_STEPS, 8))
STATE0 = np.array([2.0, 2.0, 0.3, 0.05, -0.02, 0.1])
# Departures from the nominal hardware, so the gradient is taken away from zeros.
VALUES0 = {
    "mass": 4.5,
    "inertia": 1.0,
    "com_offset": np.array([0.004, -0.003]),
    "thrust_scale": 1.0 + 0.05 * RNG.standard_normal(8),
    "misalignment": 0.02 * RNG.standard_normal(8),
    "bearing_flow": 1.7e-4,
    "exhaust_velocity": 470.0,
}
# Loss weights on [x, y, theta, v_x, v_y, r] and the final tank pressure.
STATE_WEIGHTS = np.array([1.0, -2.0, 0.5, 3.0, 1.5, -1.0])


def _base():
    return default_params(jnp.float64)


def _start_pressure(params):
    # Between the bearing and thruster set points: thrust follows the supply,
    # so the air parameters reach the pose as well as the tank.
    return params.air.ambient_pressure_bar + params.air.thruster_set_bar_gauge - 0.1  # absolute


def slider_loss(values):
    params = set_many(_base(), values)
    s = slider_model.initial_slider(jnp.asarray(STATE0), _start_pressure(params), params)

    def body(s, m):
        s, _ = slider_model.control_step(params, s, m)
        return s, None

    s, _ = jax.lax.scan(body, s, jnp.asarray(MAGNITUDES_N))
    final_p = air_model.tank_pressure_bar(s.air, params.air)
    return jnp.dot(jnp.asarray(STATE_WEIGHTS), s.state) + final_p, s.grounded


def world_loss(values):
    base = _base()
    wp = default_world_params(1, jnp.float64, slider=set_many(base, values), thrust_noise_std=0.05)
    ws = initial_world_state(wp, jnp.asarray(STATE0)[None], _start_pressure(base))
    key = jax.random.PRNGKey(3)

    def body(ws, xs):
        m, k = xs
        ws, _ = step(wp, ws, m[None], key=k)
        return ws, None

    ws, _ = jax.lax.scan(body, ws, (jnp.asarray(MAGNITUDES_N), jax.random.split(key, N_STEPS)))
    final_p = air_model.tank_pressure_bar(ws.sliders.air, wp.slider.air)[0]
    return jnp.dot(jnp.asarray(STATE_WEIGHTS), ws.sliders.state[0]) + final_p, ws.sliders.grounded[0]


def _check_against_fd(loss):
    flat0, unravel = ravel_pytree({k: jnp.asarray(v, jnp.float64) for k, v in VALUES0.items()})
    steps = ravel_pytree({k: jnp.full(np.shape(v), PARAMETERS[k].typical * FD_REL_STEP) for k, v in VALUES0.items()})[0]
    f = jax.jit(lambda x: loss(unravel(x)))
    grad = jax.jit(jax.grad(lambda x: f(x)[0]))(flat0)
    assert not bool(f(flat0)[1]), "the slider grounded: the active set changed"
    eye = jnp.eye(flat0.size) * steps
    plus = jax.vmap(lambda e: f(flat0 + e)[0])(eye)
    minus = jax.vmap(lambda e: f(flat0 - e)[0])(eye)
    fd = (plus - minus) / (2 * steps)
    g, d = unravel(grad), unravel(fd)
    for name in VALUES0:
        gi, di = np.atleast_1d(np.asarray(g[name])), np.atleast_1d(np.asarray(d[name]))
        assert np.all(np.isfinite(gi)), name
        assert np.max(np.abs(di)) > 0, f"{name}: the loss does not depend on it (test cannot fail)"
        err = np.max(np.abs(gi - di)) / np.max(np.abs(di))
        assert err < GRAD_RTOL, f"{name}: grad {gi} vs finite differences {di} (relative error {err:.2e})"


def test_slider_rollout_gradients_match_finite_differences():
    _check_against_fd(slider_loss)


# Slow tier: the float64 gradient of a scanned world rollout is one of the
# quick tier's largest compiles; the slider rollout's check above stays quick.
@pytest.mark.slow
def test_world_rollout_gradients_match_finite_differences():
    _check_against_fd(world_loss)


def test_pwm_command_gradient_is_exactly_zero():
    # The real PWM rounds the duty to the 10 ms quantum: piecewise constant in
    # the command, so its derivative is zero almost everywhere (docs/fit.md).
    params = _base()
    s = slider_model.initial_slider(jnp.asarray(STATE0), 200.0, params)

    def loss(m):
        out, _ = slider_model.control_step(params, s, m)
        return jnp.dot(jnp.asarray(STATE_WEIGHTS), out.state)

    g = jax.grad(loss)(jnp.asarray(MAGNITUDES_N[0]))
    assert np.all(np.asarray(g) == 0.0)
