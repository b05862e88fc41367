"""Air system: the gas law, monotone and non-negative accounting, regulators,
float32 accounting, and the paper's initial trial."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import pytest

from formation import air as air_model
from formation.params import default_air, default_params
from formation.slider import initial_slider, substep
from formation.trial import TRIAL_FLIGHT_TIME_S, fly_trial

FLIGHT_TIME_RTOL = 0.05  # the issue: 7 min within 5 %
PRECISION_AGREEMENT_S = 0.5  # float32 and float64 flights agree to one control step
INVERSE_RTOL = {jnp.float32: 1e-6, jnp.float64: 1e-13}


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_pressure_and_mass_are_inverse(dtype):
    air = default_air(dtype)
    p = jnp.asarray(np.linspace(1.0, 300.0, 50), dtype)
    back = air_model.pressure_from_mass(air_model.mass_from_pressure(p, air), air)
    np.testing.assert_allclose(np.asarray(back), np.asarray(p), rtol=INVERSE_RTOL[dtype])


def test_tank_mass_at_200_bar():
    # 1.2 L of air at 200 bar, 293 K: 0.285 kg ideal, /1.05 with Z = 1.05.
    m = float(air_model.mass_from_pressure(200.0, default_air(jnp.float64)))
    assert m == pytest.approx(200e5 * 1.2e-3 / (287.05 * 293.15) / 1.05, rel=1e-12)


def test_draw_never_increases_never_negative():
    air = default_air(jnp.float64)
    s = air_model.initial_air(jnp.asarray(2.0), air)
    rng = np.random.default_rng(0)
    masses = [float(air_model.tank_mass_kg(s))]
    for amount in rng.exponential(2e-4, 200):
        s = air_model.draw(s, jnp.asarray(amount))
        masses.append(float(air_model.tank_mass_kg(s)))
    masses = np.array(masses)
    assert np.all(np.diff(masses) <= 0)
    assert np.all(masses >= 0)
    assert masses[-1] == 0.0  # drained: an overdraw empties the tank, no further
    s = air_model.draw(s, jnp.asarray(-1.0))  # a negative draw adds nothing
    assert float(air_model.tank_mass_kg(s)) == 0.0


def test_regulators():
    air = default_air(jnp.float64)
    assert float(air_model.thrust_supply_factor(200.0, air)) == 1.0
    assert float(air_model.thrust_supply_factor(3.5, air)) == pytest.approx(0.5)
    assert bool(air_model.lifted(5.0, air)) and not bool(air_model.lifted(4.99, air))
    assert float(air_model.bearing_flow_kg_s(100.0, air)) == pytest.approx(float(air.bearing_flow_kg_s))


def test_float32_accounting_keeps_substep_draws():
    # One substep of bearing flow (1.7e-6 kg) is far above float32's ulp; a
    # single valve's substep draw at 1e-8 kg is below it. Compensated, 10,000
    # such draws remove 1e-4 kg in float32 as in exact arithmetic.
    air = default_air(jnp.float32)
    s = air_model.initial_air(jnp.asarray(200.0, jnp.float32), air)
    m0 = float(np.float64(air_model.tank_mass_kg(s)))
    draw = jax.jit(lambda s: jax.lax.fori_loop(0, 10_000, lambda i, s: air_model.draw(s, jnp.float32(1e-8)), s))
    s = draw(s)
    used = m0 - float(np.float64(s.mass_kg) - np.float64(s.compensation_kg))
    assert used == pytest.approx(1e-4, rel=1e-3)
    # Uncompensated float32 would have lost every draw: 0.27 + -1e-8 == 0.27.
    assert np.float32(m0) - np.float32(1e-8) == np.float32(m0)


@pytest.fixture(scope="module")
def trials():
    return {dt: fly_trial(default_params(dt)) for dt in (jnp.float32, jnp.float64)}


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_initial_trial_flies_seven_minutes(trials, dtype):
    out = trials[dtype]
    assert out["flight_time_s"] == pytest.approx(TRIAL_FLIGHT_TIME_S, rel=FLIGHT_TIME_RTOL)
    flown = out["time_s"] <= out["flight_time_s"]
    # The RC profile holds the paper's 30 % one-valve-equivalent on-time.
    assert out["open_valves"][flown].mean() == pytest.approx(0.30, abs=0.01)
    assert np.all(np.diff(out["air_used_kg"]) >= 0)
    assert np.all(out["pressure_bar"] >= 0)


def test_initial_trial_same_in_float32_and_float64(trials):
    t32, t64 = trials[jnp.float32]["flight_time_s"], trials[jnp.float64]["flight_time_s"]
    assert abs(t32 - t64) <= PRECISION_AGREEMENT_S
    np.testing.assert_allclose(trials[jnp.float32]["air_used_kg"], trials[jnp.float64]["air_used_kg"], rtol=1e-4, atol=1e-6)


def test_thrust_falls_below_the_thruster_set_point():
    params = default_params(jnp.float64)
    forward = jnp.zeros(8, bool).at[jnp.array([2, 4])].set(True)
    for p_bar, factor in ((200.0, 1.0), (7.0, 1.0), (6.0, 6 / 7)):
        s = initial_slider(jnp.zeros(6), p_bar, params)
        _, trace = substep(params, s, forward)
        np.testing.assert_allclose(np.asarray(trace.thrust_n)[[2, 4]], 0.7 * factor, rtol=1e-12)
        expected = (float(params.air.bearing_flow_kg_s) + 1.4 * factor / float(params.air.exhaust_velocity_m_s)) * 0.01
        assert float(trace.air_used_kg) == pytest.approx(expected, rel=1e-12)


def test_substep_reports_its_physics():
    # formation.air.substep is the one home of the per-substep air physics:
    # its thrust scale is the start state's, its draw what the tank lost, and
    # the cached pressure the gas law's.
    air = default_air(jnp.float64)
    for p_bar in (200.0, 6.0):
        s = air_model.initial_air(p_bar, air)
        new, step = air_model.substep(s, air, jnp.asarray(1.4), 0.01)
        assert float(step.supply_factor) == float(air_model.supply_factor(s, air))
        lost = float(air_model.tank_mass_kg(s) - air_model.tank_mass_kg(new))
        assert lost == pytest.approx(float(step.used_kg), rel=1e-9)
        gas_law = float(air_model.pressure_from_mass(air_model.tank_mass_kg(new), air))
        assert float(step.pressure_bar) == float(new.pressure_bar) == pytest.approx(gas_law, rel=1e-14)
        assert bool(step.lifted) == bool(air_model.lifted(new.pressure_bar, air))
