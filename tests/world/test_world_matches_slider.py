"""Property test: one agent of the world, away from edges and others, flies
the lone slider's model (``formation.slider.substep``, one substep at a time)
over thrust noise, table tilt, hardware errors (thrust scale, misalignment),
stuck valves, low supply pressure and grounding (issue 11).

The world runs the same stage functions, but carries the heading's cos/sin
across the substeps of a control step while ``substep`` recomputes them from
the heading every substep, so the two agree to float64 rounding, not bit for bit.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from formation import pwm  # noqa: E402
from formation.params import default_params  # noqa: E402
from formation.slider import initial_slider, substep  # noqa: E402
from formation.world import default_world_params, initial_world_state, step  # noqa: E402
from formation.world.params import tilt_accel_m_s2  # noqa: E402

F64 = jnp.float64
STATE_ATOL = 1e-11  # m, rad, m/s over one control step in float64
AIR_RTOL = 1e-12
N = 8


@jax.jit
def _world(params, state, command, key):
    return step(params, state, command, key=key)


@jax.jit
def _reference(params, one, slider, command, key, noise_std):
    """The lone slider, substep by substep, with the world's noise and tilt."""
    noise = jnp.maximum(1.0 + noise_std * jax.random.normal(key, (1, N), F64), 0.0)[0]
    accel = tilt_accel_m_s2(params.table)
    pattern = pwm.control_pattern(command, one.thrusters.max_thrust_n, one.timing)

    def body(s, valve_open):
        s, tr = substep(one, s, valve_open, accel, thrust_noise=noise)
        return s, tr.air_used_kg

    s, used = jax.lax.scan(body, slider, pattern)
    return s, jnp.sum(used)


cases = st.fixed_dictionaries(
    {
        "command": st.lists(st.floats(0.0, 0.8), min_size=N, max_size=N),
        "noise_std": st.sampled_from([0.0, 0.05, 0.3]),
        "tilt_rad": st.floats(0.0, 0.01),
        "azimuth_rad": st.floats(-np.pi, np.pi),
        "scale": st.lists(st.floats(0.8, 1.2), min_size=N, max_size=N),
        "misalign_rad": st.lists(st.floats(-0.1, 0.1), min_size=N, max_size=N),
        "stuck": st.lists(st.sampled_from(["ok", "open", "closed"]), min_size=N, max_size=N),
        "pressure_bar": st.sampled_from([200.0, 6.0, 5.02, 5.0005]),
        "heading_rad": st.floats(-np.pi, np.pi),
        "velocity": st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3),
        "seed": st.integers(0, 2**16),
    }
)


@settings(max_examples=25, deadline=None)
@given(cases)
def test_world_agent_flies_the_slider_model(case):
    one = default_params(F64)
    th = one.thrusters
    stuck = np.array(case["stuck"])
    one = one.replace(
        thrusters=th.replace(
            thrust_scale=jnp.asarray(case["scale"], F64),
            misalignment_rad=jnp.asarray(case["misalign_rad"], F64),
            stuck_open=jnp.asarray(stuck == "open"),
            stuck_closed=jnp.asarray(stuck == "closed"),
        )
    )
    params = default_world_params(
        1, F64, slider=one, thrust_noise_std=case["noise_std"], tilt_rad=case["tilt_rad"], tilt_azimuth_rad=case["azimuth_rad"]
    )
    s6 = jnp.asarray([2.0, 2.0, case["heading_rad"], *case["velocity"]], F64)
    state = initial_world_state(params, s6[None], case["pressure_bar"])
    command = jnp.asarray(case["command"], F64)
    key = jax.random.key(case["seed"])
    out, ev = _world(params, state, command[None], key)
    ref, used = _reference(params, one, initial_slider(s6, case["pressure_bar"], one), command, key, case["noise_std"])
    got = np.asarray(out.sliders.state[0])
    want = np.asarray(ref.state)
    np.testing.assert_allclose(got[:2], want[:2], atol=STATE_ATOL)
    assert abs((got[2] - want[2] + np.pi) % (2 * np.pi) - np.pi) < STATE_ATOL
    np.testing.assert_allclose(got[3:], want[3:], atol=STATE_ATOL)
    assert bool(out.sliders.grounded[0]) == bool(ref.grounded)
    np.testing.assert_allclose(float(ev.air_used_kg[0]), float(used), rtol=AIR_RTOL)
    np.testing.assert_allclose(float(out.sliders.air.mass_kg[0]), float(ref.air.mass_kg), rtol=AIR_RTOL)
