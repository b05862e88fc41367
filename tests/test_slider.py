"""One slider through a control step: PWM-driven thrust, air drawn as valves
fire, grounding, faults, and batching over agents and environments."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import pytest

from formation import air as air_model
from formation.params import default_params
from formation.slider import batched_control_step, control_step, initial_slider

AIR_RTOL = 1e-9


@pytest.fixture(scope="module")
def p64():
    return default_params(jnp.float64)


_step = jax.jit(control_step)


def _air_used(params, before, after):
    return float(air_model.tank_mass_kg(before.air) - air_model.tank_mass_kg(after.air))


def test_air_drawn_as_valves_fire(p64):
    s = initial_slider(jnp.zeros(6), 200.0, p64)
    idle, _ = _step(p64, s, jnp.zeros(8))
    half = jnp.full(8, 0.35)  # every valve open half of each period
    fired, trace = _step(p64, s, half)
    bearings = float(p64.air.bearing_flow_kg_s) * 0.5
    assert _air_used(p64, s, idle) == pytest.approx(bearings, rel=AIR_RTOL)
    valve_seconds = float(jnp.sum(trace.valve_open_s))
    assert valve_seconds == pytest.approx(8 * 0.25)
    expected = bearings + valve_seconds * 0.7 / float(p64.air.exhaust_velocity_m_s)
    assert _air_used(p64, s, fired) == pytest.approx(expected, rel=AIR_RTOL)
    # Balanced: all eight at the same duty give no net wrench.
    np.testing.assert_allclose(np.asarray(fired.state), 0.0, atol=1e-12)


def test_stuck_open_fires_without_command_and_stuck_closed_never(p64):
    th = p64.thrusters
    p = p64.replace(thrusters=th.replace(stuck_open=th.stuck_open.at[2].set(True), stuck_closed=th.stuck_closed.at[4].set(True)))
    s = initial_slider(jnp.zeros(6), 200.0, p)
    forward = jnp.zeros(8).at[jnp.array([2, 4])].set(0.7)
    out, trace = _step(p, s, forward)
    open_s = np.asarray(trace.valve_open_s)
    assert open_s[2] == pytest.approx(0.5) and open_s[4] == 0.0
    assert float(jnp.sum(trace.impulse_n_s)) == pytest.approx(0.35)
    # T3 alone: half the forward force (to the Coriolis coupling of the spin it
    # starts), and the torque of an off-centre push.
    assert float(out.state[3]) == pytest.approx(0.7 / 4.436 * 0.5, rel=1e-4)
    # T3 pushes +X below the centre (y = -0.14 m): tau = -r_y F_x > 0.
    assert float(out.state[5]) > 0.0


def test_grounded_slider_stops_and_stays(p64):
    s = initial_slider(jnp.array([1.0, 1.0, 0.0, 0.2, 0.0, 0.1]), 6.05, p64)  # just above the lift threshold, 6.013 bar
    out = s
    for _ in range(4):
        out, _ = _step(p64, out, jnp.full(8, 0.7))
    assert bool(out.grounded)
    np.testing.assert_array_equal(np.asarray(out.state[3:]), 0.0)
    again, _ = _step(p64, out, jnp.full(8, 0.7))
    np.testing.assert_array_equal(np.asarray(again.state), np.asarray(out.state))


def test_batched_over_environments_and_agents_matches_single():
    params = default_params(jnp.float32)
    rng = np.random.default_rng(3)
    states = jnp.asarray(rng.uniform(-0.1, 0.1, (3, 4, 6)), jnp.float32)
    cmd = jnp.asarray(rng.uniform(0, 0.7, (3, 4, 8)), jnp.float32)
    sliders = jax.vmap(jax.vmap(lambda st: initial_slider(st, 150.0, params)))(states)
    out, trace = jax.jit(batched_control_step)(params, sliders, cmd)
    assert out.state.shape == (3, 4, 6) and trace.valve_open_s.shape == (3, 4, 8)
    single, _ = _step(params, jax.tree.map(lambda x: x[2, 1], sliders), cmd[2, 1])
    np.testing.assert_allclose(np.asarray(out.state[2, 1]), np.asarray(single.state), rtol=1e-6, atol=1e-7)


def test_batched_with_per_slider_params():
    base = default_params(jnp.float64)
    masses = jnp.array([4.0, 8.0])
    params = jax.tree.map(lambda x: jnp.broadcast_to(x, (2,) + x.shape), base)
    params = params.replace(platform=params.platform.replace(mass_kg=masses))
    sliders = jax.vmap(lambda _: initial_slider(jnp.zeros(6), 200.0, base))(jnp.arange(2))
    forward = jnp.zeros((2, 8)).at[:, jnp.array([2, 4])].set(0.7)
    out, _ = batched_control_step(params, sliders, forward)
    np.testing.assert_allclose(np.asarray(out.state[:, 3]), 1.4 / np.asarray(masses) * 0.5, rtol=1e-9)


GRAD_RTOL = 1e-5  # issue 16: central differences in float64 where nothing switches
FD_STEP_N = 1e-6


def test_average_actuation_delivers_the_command_and_is_differentiable(p64):
    from formation.params import Timing

    p = p64.replace(timing=Timing(actuation="average"))
    s = initial_slider(jnp.array([1.0, 1.0, 0.3, 0.05, 0.0, 0.02]), 200.0, p)
    cmd = jnp.array([0.1, 0.2, 0.33, 0.05, 0.6, 0.0, 0.45, 0.25])
    out, trace = _step(p, s, cmd)
    # Every valve delivers magnitude / max of its thrust for the whole step.
    np.testing.assert_allclose(np.asarray(trace.impulse_n_s), np.asarray(cmd) * 0.5, rtol=1e-12)
    thrust_air = float(jnp.sum(cmd)) * 0.5 / float(p.air.exhaust_velocity_m_s)
    bearings = float(p.air.bearing_flow_kg_s) * 0.5
    assert float(trace.air_used_kg) == pytest.approx(bearings + thrust_air, rel=AIR_RTOL)

    def final(c):
        return jnp.sum(control_step(p, s, c)[0].state * jnp.array([1.0, -2.0, 0.5, 3.0, 1.0, 2.0]))

    grad = jax.jit(jax.grad(final))(cmd)
    assert np.all(np.isfinite(grad)) and np.any(np.abs(grad) > 0)
    # Every central difference in one compiled call (calling `final` eagerly
    # traced and compiled the substep loop again for each of the 16 points).
    steps = FD_STEP_N * jnp.eye(8)
    values = jax.jit(jax.vmap(final))(jnp.concatenate([cmd + steps, cmd - steps]))
    fd = np.asarray((values[:8] - values[8:]) / (2 * FD_STEP_N))
    # The unused thruster (command 0) sits on the clip's edge: compare the others.
    np.testing.assert_allclose(np.asarray(grad)[cmd > 0], fd[np.asarray(cmd) > 0], rtol=GRAD_RTOL)
