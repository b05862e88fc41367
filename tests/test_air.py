"""Air system: the real-gas law against reference data, the tank floored at
ambient, regulators, bearings and nozzles below their set points (choked and
unchoked), the thermal model, float32 accounting, and the paper's initial trial."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import pytest

from formation import air as air_model
from formation import gas
from formation.params import DEFAULT_EXHAUST_VELOCITY_M_S, NOZZLE_EFFICIENCY, default_air, default_params
from formation.slider import initial_slider, substep
from formation.trial import TRIAL_FLIGHT_TIME_S, TRIAL_PRESSURE_BAR, fly_trial

F64 = jnp.float64
FLIGHT_TIME_RTOL = 0.05  # the paper: "about 7 minutes"
PRECISION_AGREEMENT_S = 0.5  # float32 and float64 flights agree to one control step
INVERSE_RTOL = {jnp.float32: 2e-6, jnp.float64: 1e-12}
Z_RTOL = 1.5e-3  # the virial fit against the reference equation of state, 1-300 bar, 293-300 K
JT_TOL_K = 1.3  # the fitted Joule-Thomson drop against the reference isenthalps
GATE_ULPS_RTOL = 2.5e-7  # float32: the gate's branches against the plain nozzle, to rounding (2 ulps)
ISENTROPE_TOL_K = 4.0  # adiabatic blowdown (cv of the ideal gas) against the reference isentrope
CONTINUITY_PER_BAR = 1.0  # |f(p_set + e) - f(p_set - e)| / e stays bounded (relative units / bar)

# Compressibility factor Z = p / (rho R T) of air: the reference equation of
# state of Lemmon, Jacobsen, Penoncello & Friend, J. Phys. Chem. Ref. Data 29,
# 331 (2000) (the one NIST's WebBook and REFPROP use), evaluated with CoolProp
# 8.0.0. Columns: bar absolute, Z at 293.15 K, Z at 300 K.
Z_TABLE = (
    (1.0, 0.99963, 0.99969),
    (10.0, 0.99654, 0.99716),
    (20.0, 0.99363, 0.99484),
    (50.0, 0.98791, 0.99076),
    (100.0, 0.98814, 0.99308),
    (150.0, 1.00101, 1.00701),
    (200.0, 1.02602, 1.03207),
    (250.0, 1.06124, 1.06657),
    (300.0, 1.10428, 1.10838),
)
# Same source: density at 200 bar, 293.15 K, kg/m^3.
RHO_200_BAR_KG_M3 = 231.648
# Same source: air throttled (isenthalpic) from p bar at 293.15 K into
# 8.01325 bar absolute (7 bar gauge): temperature drop, K.
JT_TABLE = ((300.0, 41.96), (200.0, 34.02), (150.0, 27.52), (100.0, 19.20), (50.0, 9.28), (20.0, 2.73), (10.0, 0.46))
# Same source: the isentrope from 200 bar, 293.15 K: temperature at p bar, K.
ISENTROPE_TABLE = ((150.0, 269.68), (100.0, 239.32), (50.0, 194.41), (20.0, 147.36), (8.0, 112.03))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_pressure_and_mass_are_inverse(dtype):
    air = default_air(dtype)
    p = jnp.asarray(np.linspace(1.1, 300.0, 50), dtype)
    for t in (293.15, 240.0):
        t = jnp.asarray(t, dtype)
        back = air_model.pressure_from_mass(air_model.mass_from_pressure(p, air, t), air, t)
        np.testing.assert_allclose(np.asarray(back), np.asarray(p), rtol=INVERSE_RTOL[dtype])


@pytest.mark.parametrize("column, temperature_k", [(1, 293.15), (2, 300.0)])
def test_compressibility_against_reference_table(column, temperature_k):
    air = default_air(F64)
    t = jnp.asarray(temperature_k)
    for row in Z_TABLE:
        p = row[0]
        rho = float(air_model.mass_from_pressure(p, air, t)) / 1.2e-3
        z = p * 1e5 / (rho * 287.05 * temperature_k)
        assert z == pytest.approx(row[column], rel=Z_RTOL), f"Z({p} bar, {temperature_k} K)"


def test_tank_mass_at_200_bar():
    m = float(air_model.mass_from_pressure(200.0, default_air(F64)))
    assert m == pytest.approx(RHO_200_BAR_KG_M3 * 1.2e-3, rel=Z_RTOL)


def test_default_exhaust_velocity_is_the_nozzle_at_7_bar_gauge():
    ideal = float(gas.ideal_exhaust_velocity_m_s(8.01325, 1.01325, 293.15, 1.4, 287.05))
    assert DEFAULT_EXHAUST_VELOCITY_M_S == pytest.approx(NOZZLE_EFFICIENCY * ideal, rel=1e-6)


def test_set_points_are_gauge():
    air = default_air(F64)
    assert float(air_model.thrust_supply_factor(8.01325, air)) == pytest.approx(1.0, rel=1e-12)
    assert float(air_model.thrust_supply_factor(7.9, air)) < 1.0
    assert float(air_model.bearing_flow_kg_s(6.01325, air)) == pytest.approx(float(air.bearing_flow_kg_s), rel=1e-12)
    assert bool(air_model.lifted(6.01325, air)) and not bool(air_model.lifted(6.0132, air))


def test_nozzle_choked_and_unchoked():
    pa, g = 1.01325, 1.4
    crit = float(gas.critical_pressure_ratio(g))
    assert crit == pytest.approx(0.52828, rel=1e-4)
    p_star = pa / crit
    thrust = jax.vmap(jax.value_and_grad(lambda p: gas.nozzle_thrust_per_area(p, pa, g)))
    flux = jax.vmap(jax.value_and_grad(lambda p: gas.nozzle_mass_flux(p, pa, g)))
    e = 1e-7
    ps = jnp.asarray([p_star - e, p_star + e])
    for f in (thrust, flux):
        (v, dv) = f(ps)
        # Value and slope continuous across the switch.
        assert abs(float(v[1] - v[0])) < 10 * e
        assert float(dv[1]) == pytest.approx(float(dv[0]), rel=1e-5)
    # Choked: exit at the sonic pressure, the mass flow proportional to p0.
    v, _ = flux(jnp.asarray([4.0, 8.0]))
    assert float(v[1]) == pytest.approx(2.0 * float(v[0]), rel=1e-12)
    # Unchoked at 1.5 bar: exit at ambient, M from the isentropic relation.
    m2 = 5.0 * ((1.5 / pa) ** (0.4 / 1.4) - 1.0)
    assert float(gas.nozzle_thrust_per_area(1.5, pa, g)) == pytest.approx(1.4 * pa * m2, rel=1e-12)
    # Nothing at ambient (and finite slopes there).
    v, dv = thrust(jnp.asarray([pa, pa]))
    assert float(v[0]) == 0.0 and np.isfinite(float(dv[0]))
    v, dv = flux(jnp.asarray([pa, pa]))
    assert float(v[0]) == 0.0 and np.isfinite(float(dv[0]))


@pytest.mark.parametrize("name", ["thrust", "thruster_flow", "bearing_flow"])
def test_flows_continuous_at_set_points(name):
    air = default_air(F64)
    fns = {
        "thrust": (lambda p: air_model.thrust_supply_factor(p, air), 8.01325, 1.0),
        "thruster_flow": (
            lambda p: air_model.thruster_flow_per_newton(air_model.initial_air(p, air), air) * air.exhaust_velocity_m_s,
            8.01325,
            1.0,
        ),
        "bearing_flow": (lambda p: air_model.bearing_flow_kg_s(p, air) / air.bearing_flow_kg_s, 6.01325, 1.0),
    }
    f, p_set, at_set = fns[name]
    assert float(f(p_set)) == pytest.approx(at_set, rel=1e-12)
    for e in (1e-3, 1e-6):
        assert abs(float(f(p_set + e)) - float(f(p_set - e))) <= CONTINUITY_PER_BAR * e
    assert float(f(200.0)) == pytest.approx(at_set, rel=1e-12)  # regulated above the set point
    assert float(f(1.01325)) == 0.0  # nothing flows at ambient
    below = np.array([float(f(p)) for p in np.linspace(1.02, p_set, 30)])
    assert np.all(np.diff(below) > 0)  # and follows the supply monotonically in between


def _drain(air, pressure_bar, thrust_n, substeps):
    s = air_model.initial_air(pressure_bar, air)
    m0 = air_model.tank_mass_kg(s)

    def body(s, _):
        s, st = air_model.substep(s, air, jnp.asarray(thrust_n), 0.01)
        return s, (st.pressure_bar, m0 - air_model.tank_mass_kg(s), st.used_kg)

    return jax.jit(lambda s: jax.lax.scan(body, s, None, length=substeps))(s)


@pytest.mark.parametrize("thermal", [False, True])
def test_tank_never_below_ambient_and_used_never_above_usable(thermal):
    # All eight valves open from 20 bar, far past empty.
    air = default_air(F64, thermal=thermal)
    _, (p, used, per_step) = _drain(air, 20.0, 8 * 0.7, 20_000)
    p, used, per_step = np.asarray(p), np.asarray(used), np.asarray(per_step)
    assert np.all(p >= 1.01325)
    usable = float(air_model.usable_mass_kg(20.0, air))
    assert np.all(used <= usable * (1 + 1e-12))
    assert used[-1] == pytest.approx(usable, rel=1e-3)  # drained to (about) ambient
    assert p[-1] == pytest.approx(1.01325, rel=1e-3)
    assert per_step[-1] < 1e-6 * per_step[0]  # the flows fall to zero with the supply


def test_adiabatic_blowdown_follows_the_isentrope():
    air = default_air(F64, thermal=True).replace(tank_wall_area_m2=jnp.asarray(0.0))
    # A slow steady draw (one valve), no wall heat: the gas left in the tank expands isentropically.
    s = air_model.initial_air(200.0, air)
    step = jax.jit(lambda s: jax.lax.fori_loop(0, 20, lambda i, s: air_model.substep(s, air, jnp.asarray(0.7), 0.01)[0], s))
    pressures, temps = [200.0], [293.15]
    while pressures[-1] > 7.5:
        s = step(s)
        pressures.append(float(s.pressure_bar))
        temps.append(float(s.temperature_k))
    order = np.argsort(pressures)
    for p, t_ref in ISENTROPE_TABLE:
        assert float(np.interp(p, np.array(pressures)[order], np.array(temps)[order])) == pytest.approx(t_ref, abs=ISENTROPE_TOL_K)


def test_joule_thomson_drop_against_reference():
    for p, drop in JT_TABLE:
        assert float(gas.joule_thomson_drop_k(p, 8.01325, 293.15)) == pytest.approx(drop, abs=JT_TOL_K)
    assert float(gas.joule_thomson_drop_k(8.01325, 8.01325, 293.15)) == 0.0


def test_thermal_nozzle_flow_goes_as_one_over_sqrt_t0():
    iso, hot = default_air(F64), default_air(F64, thermal=True)
    s = air_model.initial_air(200.0, hot)
    t0 = float(air_model.nozzle_temperature_k(s, hot))
    assert 293.15 - t0 == pytest.approx(34.02, abs=JT_TOL_K)  # the regulator's drop from 200 bar
    ratio = float(air_model.thruster_flow_per_newton(s, hot) / air_model.thruster_flow_per_newton(s, iso))
    assert ratio == pytest.approx(np.sqrt(293.15 / t0), rel=1e-12)
    # Same thrust: an ideal nozzle's thrust at fixed pressures does not depend on T0.
    assert float(air_model.supply_factor(s, hot)) == float(air_model.supply_factor(s, iso))
    # Below the set point the regulator is wide open: no drop.
    low = air_model.initial_air(5.0, hot)
    assert float(air_model.nozzle_temperature_k(low, hot)) == pytest.approx(293.15, abs=1e-9)


def test_float32_accounting_keeps_substep_draws():
    # A single valve's substep draw at 1e-8 kg is below float32's spacing of
    # 0.28 kg (3e-8 kg). Compensated, 10,000 such draws remove 1e-4 kg in
    # float32 as in exact arithmetic.
    air = default_air(jnp.float32)
    s = air_model.initial_air(jnp.asarray(200.0, jnp.float32), air)
    m0 = float(np.float64(air_model.tank_mass_kg(s)))
    draw = jax.jit(lambda s: jax.lax.fori_loop(0, 10_000, lambda i, s: air_model.draw(s, jnp.float32(1e-8), air), s))
    s = draw(s)
    used = m0 - float(np.float64(s.mass_kg) - np.float64(s.compensation_kg))
    assert used == pytest.approx(1e-4, rel=1e-3)
    # Uncompensated float32 would have lost every draw: 0.28 + -1e-8 == 0.28.
    assert np.float32(m0) - np.float32(1e-8) == np.float32(m0)


def test_substep_reports_its_physics():
    # formation.air.substep is the one home of the per-substep air physics:
    # its thrust scale is the start state's, its draw what the tank lost, and
    # the cached pressure the gas law's.
    for air in (default_air(F64), default_air(F64, thermal=True)):
        for p_bar in (200.0, 6.5):
            s = air_model.initial_air(p_bar, air)
            new, step = air_model.substep(s, air, jnp.asarray(1.4), 0.01)
            assert float(step.supply_factor) == float(air_model.supply_factor(s, air))
            lost = float(air_model.tank_mass_kg(s) - air_model.tank_mass_kg(new))
            assert lost == pytest.approx(float(step.used_kg), rel=1e-9)
            gas_law = float(air_model.pressure_from_mass(air_model.tank_mass_kg(new), air, new.temperature_k))
            assert float(step.pressure_bar) == float(new.pressure_bar) == pytest.approx(gas_law, rel=1e-14)
            assert bool(step.lifted) == bool(air_model.lifted(new.pressure_bar, air))


def test_thrust_and_flow_below_the_thruster_set_point():
    params = default_params(F64)
    forward = jnp.zeros(8, bool).at[jnp.array([2, 4])].set(True)
    for p_bar in (200.0, 8.01325, 6.5):
        s = initial_slider(jnp.zeros(6), p_bar, params)
        factor = float(air_model.thrust_supply_factor(p_bar, params.air))
        _, trace = substep(params, s, forward)
        np.testing.assert_allclose(np.asarray(trace.thrust_n)[[2, 4]], 0.7 * factor, rtol=1e-12)
        per_n = float(air_model.thruster_flow_per_newton(s.air, params.air))
        expected = (float(air_model.bearing_flow_kg_s(p_bar, params.air)) + 1.4 * per_n) * 0.01
        assert float(trace.air_used_kg) == pytest.approx(expected, rel=1e-12)
    # At 6.5 bar (choked) the thrust goes as 1.268 p0 - pa: a little below p0 / p_set.
    assert 0.78 < float(air_model.thrust_supply_factor(6.5, params.air)) < 6.5 / 8.01325


@pytest.fixture(scope="module")
def trials():
    out = {}
    for dtype in (jnp.float32, jnp.float64):
        for thermal in (False, True):
            params = default_params(dtype).replace(air=default_air(dtype, thermal=thermal))
            out[dtype, thermal] = fly_trial(params)
    return out


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_initial_trial_flies_seven_minutes(trials, dtype):
    out = trials[dtype, False]
    assert out["flight_time_s"] == pytest.approx(TRIAL_FLIGHT_TIME_S, rel=FLIGHT_TIME_RTOL)
    flown = out["time_s"] <= out["flight_time_s"]
    # The RC profile holds the paper's 30 % one-valve-equivalent on-time.
    assert out["open_valves"][flown].mean() == pytest.approx(0.30, abs=0.01)


@pytest.mark.parametrize("thermal", [False, True])
def test_trial_tank_floors_at_ambient(trials, thermal):
    out = trials[F64, thermal]
    usable = float(air_model.usable_mass_kg(TRIAL_PRESSURE_BAR, default_air(F64)))
    assert np.all(np.diff(out["air_used_kg"]) >= 0)
    assert np.all(out["air_used_kg"] <= usable * (1 + 1e-12))
    assert np.all(out["pressure_bar"] >= 1.01325)


@pytest.mark.parametrize("thermal", [False, True])
def test_initial_trial_same_in_float32_and_float64(trials, thermal):
    o32, o64 = trials[jnp.float32, thermal], trials[jnp.float64, thermal]
    assert abs(o32["flight_time_s"] - o64["flight_time_s"]) <= PRECISION_AGREEMENT_S
    np.testing.assert_allclose(o32["air_used_kg"], o64["air_used_kg"], rtol=1e-4, atol=1e-6)


def test_thermal_trial_is_colder_and_shorter(trials):
    iso, hot = trials[F64, False], trials[F64, True]
    flown = hot["time_s"] <= hot["flight_time_s"]
    assert np.all(hot["temperature_k"] <= 293.15 + 1e-9) and hot["temperature_k"][flown].min() < 280.0
    # A colder tank holds less pressure for its mass and colder nozzles pass
    # more air per newton: the flight is shorter (docs/air.md quantifies it).
    assert hot["flight_time_s"] < iso["flight_time_s"] - 5.0


@pytest.mark.parametrize("thermal", [False, True])
def test_air_used_has_finite_gradients_in_the_fittable_parameters(thermal):
    # formation fit estimates bearing_flow_kg_s and exhaust_velocity_m_s: the
    # air drawn must be differentiable in them, at a full tank, below the set
    # points (unchoked included) and at ambient.
    def used(flow, c, p_bar, what):
        air = default_air(F64, thermal=thermal).replace(bearing_flow_kg_s=flow, exhaust_velocity_m_s=c)
        s = air_model.initial_air(p_bar, air)

        def body(i, carry):
            s, total = carry
            s, step = air_model.substep(s, air, jnp.asarray(1.4), 0.01)
            return s, total + step.used_kg

        s, total = jax.lax.fori_loop(0, 20, body, (s, 0.0))
        return total if what == "used" else s.pressure_bar

    air = default_air(F64)
    for what in ("used", "pressure"):
        grad = jax.jit(jax.grad(lambda f, c, p: used(f, c, p, what), argnums=(0, 1)))
        for p_bar in (200.0, 7.0, 1.5, 1.01325):
            g = grad(air.bearing_flow_kg_s, air.exhaust_velocity_m_s, jnp.asarray(p_bar))
            assert all(np.isfinite(float(x)) for x in g), (what, p_bar, g)
        if what == "used":
            g = grad(air.bearing_flow_kg_s, air.exhaust_velocity_m_s, jnp.asarray(200.0))
            assert float(g[0]) > 0 and float(g[1]) < 0  # more bearing flow draws more; a faster exhaust less


@pytest.mark.slow
def test_gated_nozzle_of_a_large_batch_is_the_nozzle():
    # vmap over at least GATE_MIN_SLIDERS tanks: the substep's nozzle ratios
    # take the choked-only branch when every nozzle of the batch is choked,
    # the full nozzle otherwise: the plain nozzle's values either way, to
    # float32 rounding (the same expressions, compiled in another context:
    # a last-bit difference in about 1 % of these; bit for bit in the world
    # rollouts of docs/performance.md); derivatives the plain nozzle's.
    air = default_air(jnp.float32)
    n = air_model.GATE_MIN_SLIDERS
    gated = jax.jit(jax.vmap(lambda p: air_model._substep_ratios(p, air)))
    plain = jax.jit(jax.vmap(lambda p: air_model._nozzle_ratios(p, air)))
    high = jnp.linspace(2.5, 200.0, n, dtype=jnp.float32)  # every nozzle choked
    mixed = jnp.linspace(1.0, 9.0, n, dtype=jnp.float32)  # unchoked below about 1.9 bar
    pa, g = air.ambient_pressure_bar, air.heat_capacity_ratio
    assert bool(jnp.all(gas.is_choked(air_model.thruster_supply_bar(high, air), pa, g)))
    assert not bool(jnp.all(gas.is_choked(air_model.thruster_supply_bar(mixed, air), pa, g)))
    for p in (high, mixed):
        for a, b in zip(gated(p), plain(p)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=GATE_ULPS_RTOL, atol=0.0)
    total = lambda f: jax.grad(lambda p: jnp.sum(f(p)[0] + f(p)[1]))  # noqa: E731
    for p in (high, mixed):
        np.testing.assert_allclose(np.asarray(total(gated)(p)), np.asarray(total(plain)(p)), rtol=GATE_ULPS_RTOL, atol=0.0)
