"""Float32 holds a whole flight (issue 16): a 7-minute spin at 0.8 rad/s ends
within 1e-3 rad of float64, and a slow drift within 1 mm, in the world and in
the lone slider (which share the stage functions of ``formation.slider``)."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from formation.params import default_params  # noqa: E402
from formation.slider import control_step, initial_slider  # noqa: E402
from formation.world import default_world_params, initial_world_state, step  # noqa: E402

HEADING_ATOL_RAD = 1e-3  # issue 16
POSITION_ATOL_M = 1e-3  # issue 16
FLIGHT_STEPS = 840  # 7 minutes of 0.5 s control steps
SPIN_RAD_S = 0.8
DRIFT_M_S = 0.004  # 1.7 m over the flight: stays on the 4 m table
START = (1.0, 1.5, 0.3, DRIFT_M_S, 0.0, SPIN_RAD_S)  # body velocity: rotate it below


def _start_state(dtype):
    x, y, th, vx, vy, r = START
    # The drift is inertial (+X); the state holds body-frame components.
    c, s = np.cos(th), np.sin(th)
    return jnp.asarray([x, y, th, c * vx + s * vy, -s * vx + c * vy, r], dtype)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _world_flight(dtype):
    params = default_world_params(1, dtype, thrust_noise_std=0.0)
    state = initial_world_state(params, _start_state(dtype)[None], 200.0)
    off = jnp.zeros((1, 8), dtype)

    def body(s, _):
        return step(params, s, off, key=jax.random.key(0))[0], None

    out = jax.lax.scan(body, state, None, length=FLIGHT_STEPS)[0]
    return out.sliders.state[0]


def _slider_flight(dtype):
    params = default_params(dtype)
    s0 = initial_slider(_start_state(dtype), 200.0, params)
    off = jnp.zeros(8, dtype)
    out = jax.lax.scan(lambda s, _: (control_step(params, s, off)[0], None), s0, None, length=FLIGHT_STEPS)[0]
    return out.state


@pytest.mark.parametrize("flight", [_world_flight, _slider_flight], ids=["world", "slider"])
def test_float32_spin_and_drift_hold_for_a_flight(flight):
    fly = jax.jit(flight, static_argnums=0)
    f64, f32 = (np.asarray(fly(d), np.float64) for d in (jnp.float64, jnp.float32))
    # The float64 flight itself: 0.8 rad/s for 420 s, 1.68 m along +X.
    assert abs(_wrap(f64[2] - (START[2] + SPIN_RAD_S * 420.0))) < 1e-9
    np.testing.assert_allclose(f64[:2], [START[0] + DRIFT_M_S * 420.0, START[1]], atol=1e-9)
    assert -np.pi - 1e-6 <= f32[2] <= np.pi + 1e-6  # carried wrapped
    assert abs(_wrap(f32[2] - f64[2])) < HEADING_ATOL_RAD
    np.testing.assert_allclose(f32[:2], f64[:2], atol=POSITION_ATOL_M)
