"""The air system of one slider: tank, regulators, bearings and thruster flow.

Promises (model in ``docs/air.md``; DESIGN "Air"):

* :func:`substep` is the one home of the per-substep air physics; the world
  step and :func:`formation.slider.substep` call it.
* Pressures: tank pressures are absolute bar; regulator set points are gauge
  (``AirParams.*_bar_gauge``), as the hardware sets them.
* Tank: real gas, ``p = rho R T Z(rho, T)`` (``formation.gas``), isothermal at
  room temperature by default; with ``AirParams.thermal`` its temperature
  follows the blowdown (flow work out, natural-convection heat in from a wall
  at room temperature).
* The tank never falls below ambient pressure: the draw of a substep is
  clipped at the mass it holds at ambient pressure, so "air used" never
  exceeds the usable mass (:func:`usable_mass_kg`) and every flow falls to zero
  as the tank reaches ambient.
* Regulators deliver their set point while the tank is above it and pass the
  tank pressure (wide open, their own drop neglected) below it.
* Bearings (porous restrictors, viscous flow): mass flow ``~ p_s^2 - p_a^2`` of
  their supply ``p_s``, calibrated at the set point; the slider is lifted
  while the supply holds ``lift_min_bar_gauge``.
* Thrusters: an ideal converging nozzle at the thruster supply, choked or not
  (``formation.gas``, ``formation.nozzle``): thrust and mass flow follow the supply continuously
  below the set point and vanish at ambient; at fixed pressures the mass flow
  goes as ``1 / sqrt(T0)``, ``T0`` the stagnation temperature (room
  temperature, or with ``thermal`` the tank's less the regulator's
  Joule-Thomson drop).
* Float32: the tank mass is carried as a Kahan-compensated sum (one substep
  draws 1e-8 to 1e-5 kg from about 0.28 kg, whose float32 spacing is 3e-8 kg),
  so float32 and float64 fly the same flight.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from formation import gas, nozzle
from formation.buffered import buffered
from formation.nozzle import GATE_MIN_SLIDERS  # noqa: F401  (re-exported)
from formation.params import AirParams
from formation.pytree import pytree_dataclass

_M3_PER_L = 1.0e-3
_NEWTON_ITERATIONS = 6  # density from pressure up to 300 bar: converged to rounding


@pytree_dataclass
class AirState:
    """Tank contents of one slider.

    Attributes:
        mass_kg: tank air mass, kg (the running Kahan sum).
        compensation_kg: Kahan compensation; the true mass is
            ``mass_kg - compensation_kg`` (see :func:`tank_mass_kg`).
        pressure_bar: tank pressure, bar absolute, a cache of the gas law at
            ``mass_kg`` and ``temperature_k``, kept up to date (as the other
            caches) by :func:`initial_air`, :func:`substep` and :func:`draw`. Read it (or
            :func:`tank_pressure_bar`) instead of recomputing the gas law.
        temperature_k: tank gas temperature, K (room temperature unless
            ``AirParams.thermal``).
        supply_factor: cache of :func:`thrust_supply_factor` at
            ``pressure_bar``: the thrust scale of a substep starting here.
        flux_factor: cache of the nozzles' mass flux at ``pressure_bar`` over
            that at the set point (before the stagnation temperature).
    """

    mass_kg: jnp.ndarray
    compensation_kg: jnp.ndarray
    pressure_bar: jnp.ndarray
    temperature_k: jnp.ndarray
    supply_factor: jnp.ndarray
    flux_factor: jnp.ndarray


@pytree_dataclass
class AirStep:
    """What the air system did in one substep (:func:`substep`).

    Attributes:
        supply_factor: the thrust scale of this substep, in [0, 1]: the thrust
            an open valve delivers over its thrust at the set point, from the
            supply at the substep's *start* (the same as :func:`supply_factor`
            of the state passed in).
        used_kg: air drawn from the tank over the substep, kg (>= 0).
        pressure_bar: tank pressure after the substep, bar absolute.
        lifted: bool, whether the bearings hold the slider off the table after
            the substep.
    """

    supply_factor: jnp.ndarray
    used_kg: jnp.ndarray
    pressure_bar: jnp.ndarray
    lifted: jnp.ndarray


# --- gas law -----------------------------------------------------------------


def _volume_m3(air: AirParams):
    return air.tank_volume_l * _M3_PER_L


def _z(density, temperature_k, air: AirParams):
    return gas.compressibility(density, temperature_k) if air.real_gas else jnp.ones_like(density * temperature_k)


def _temperature(temperature_k, air: AirParams):
    return air.ambient_temperature_k if temperature_k is None else temperature_k


def pressure_from_mass(mass_kg, air: AirParams, temperature_k=None):
    """Tank pressure, bar absolute: ``p = rho R T Z(rho, T)``, ``rho = m / V``.

    ``temperature_k`` defaults to room temperature (the isothermal tank).
    """
    t = _temperature(temperature_k, air)
    rho = mass_kg / _volume_m3(air)
    return rho * air.gas_constant_j_kg_k * t * _z(rho, t, air) / gas.PA_PER_BAR


def _density_from_pressure(pressure_bar, t, air: AirParams, iterations: int):
    """Solve ``rho Z(rho, T) = p / (R T)`` by Newton's method (analytic slope)."""
    q = pressure_bar * gas.PA_PER_BAR / (air.gas_constant_j_kg_k * t)
    if not air.real_gas:
        return q
    x = gas.FIT_TEMPERATURE_K / t - 1.0
    (a1, b1), (a2, b2), (a3, b3) = gas.Z_VIRIAL
    c1, c2, c3 = a1 + b1 * x, a2 + b2 * x, a3 + b3 * x
    rho = q / (1.0 + c1 * q)  # the second virial coefficient only: exact to 2e-6 at 1 bar
    for _ in range(iterations):
        f = rho * (1.0 + rho * (c1 + rho * (c2 + rho * c3))) - q
        df = 1.0 + rho * (2.0 * c1 + rho * (3.0 * c2 + rho * 4.0 * c3))
        rho = rho - f / df
    return rho


def mass_from_pressure(pressure_bar, air: AirParams, temperature_k=None):
    """Tank air mass at a pressure (bar absolute), kg: inverts
    :func:`pressure_from_mass` by Newton's method."""
    t = _temperature(temperature_k, air)
    return _density_from_pressure(pressure_bar, t, air, _NEWTON_ITERATIONS) * _volume_m3(air)


def _floor_mass_kg(air: AirParams, temperature_k):
    """The mass the tank holds at ambient pressure (two Newton steps suffice there)."""
    return _density_from_pressure(air.ambient_pressure_bar, temperature_k, air, 2) * _volume_m3(air)


def usable_mass_kg(pressure_bar, air: AirParams):
    """The air a tank filled to ``pressure_bar`` at room temperature can give
    before it reaches ambient pressure, kg: the bound of "air used"."""
    return mass_from_pressure(pressure_bar, air) - mass_from_pressure(air.ambient_pressure_bar, air)


def initial_air(pressure_bar, air: AirParams) -> AirState:
    """A tank filled to ``pressure_bar`` (absolute; at least ambient) at room temperature."""
    dtype = air.tank_volume_l.dtype
    p = jnp.maximum(jnp.asarray(pressure_bar, dtype), air.ambient_pressure_bar)
    m = jnp.asarray(mass_from_pressure(p, air), dtype)
    t = jnp.broadcast_to(air.ambient_temperature_k, m.shape).astype(dtype)
    return _cached(m, jnp.zeros_like(m), t, air)


def _pressure_bar(mass_kg, compensation_kg, temperature_k, air: AirParams):
    # max(): the inversion's rounding only; the draws keep the gas at or above ambient.
    return jnp.maximum(pressure_from_mass(mass_kg - compensation_kg, air, temperature_k), air.ambient_pressure_bar)


def _cached(mass_kg, compensation_kg, temperature_k, air: AirParams, ratios=None, index=None) -> AirState:
    """An AirState with its caches (pressure, nozzle ratios) filled in
    (``ratios``: how, :func:`_nozzle_ratios` or the substep's gated form;
    ``index``: a substep's, whose pressure a large ``vmap`` then computes
    once for its consumers, ``formation.buffered``)."""
    p = buffered(_pressure_bar, index, mass_kg, compensation_kg, temperature_k, air)
    supply, flux = (ratios or _nozzle_ratios)(p, air)
    return AirState(
        mass_kg=mass_kg,
        compensation_kg=compensation_kg,
        pressure_bar=p,
        temperature_k=temperature_k,
        supply_factor=supply,
        flux_factor=flux,
    )


def tank_mass_kg(state: AirState) -> jnp.ndarray:
    """Best estimate of the tank mass, kg."""
    return state.mass_kg - state.compensation_kg


def tank_pressure_bar(state: AirState, air: AirParams | None = None) -> jnp.ndarray:
    """Tank pressure, bar absolute (the cached ``state.pressure_bar``)."""
    del air  # kept for callers that pass it; the pressure is cached in the state
    return state.pressure_bar


# --- regulators, bearings, nozzles --------------------------------------------


def bearing_supply_bar(pressure_bar, air: AirParams):
    """Bearing regulator output, bar absolute: its set point, or the tank below it."""
    return jnp.minimum(pressure_bar, air.ambient_pressure_bar + air.bearing_set_bar_gauge)


def thruster_supply_bar(pressure_bar, air: AirParams):
    """Thruster regulator output (the nozzles' stagnation pressure), bar absolute."""
    return jnp.minimum(pressure_bar, air.ambient_pressure_bar + air.thruster_set_bar_gauge)


def lifted(pressure_bar, air: AirParams):
    """Whether the bearings hold the slider off the table at a tank pressure
    (bar absolute): their supply holds at least ``lift_min_bar_gauge``."""
    holds = air.bearing_set_bar_gauge >= air.lift_min_bar_gauge
    return holds & (pressure_bar >= air.ambient_pressure_bar + air.lift_min_bar_gauge)


def bearing_flow_kg_s(pressure_bar, air: AirParams):
    """Mass flow of the bearings, kg/s: ``bearing_flow_kg_s`` at the set point,
    ``~ p_s^2 - p_a^2`` of the supply ``p_s`` below it (viscous flow of a gas
    through a porous restrictor), zero at ambient."""
    pa = air.ambient_pressure_bar
    ps = jnp.maximum(bearing_supply_bar(pressure_bar, air), pa)
    p_set = pa + air.bearing_set_bar_gauge
    return air.bearing_flow_kg_s * (ps - pa) * (ps + pa) / ((p_set - pa) * (p_set + pa))


def thrust_supply_factor(pressure_bar, air: AirParams):
    """Thrust of an open valve over its thrust at the set point, in [0, 1]:
    the converging nozzle's thrust at the thruster supply (``formation.gas``)."""
    return _nozzle_ratios(pressure_bar, air)[0]


def _nozzle_ratios(pressure_bar, air: AirParams):
    """Thrust and mass flux of the nozzles at the thruster supply of a tank
    pressure over their values at the set point (``formation.nozzle``)."""
    return nozzle.ratios(thruster_supply_bar(pressure_bar, air), air)


def _substep_ratios(pressure_bar, air: AirParams):
    """:func:`_nozzle_ratios` of a substep's new tank pressure, the nozzle's
    unchoked flow gated for large batches (``formation.nozzle.gated_ratios``)."""
    return nozzle.gated_ratios(thruster_supply_bar(pressure_bar, air), air)


def supply_factor(state: AirState, air: AirParams) -> jnp.ndarray:
    """The thrust scale of a substep that starts from ``state``, in [0, 1].

    Cheap (reads the cache); :func:`substep` reports the same value as
    ``AirStep.supply_factor``.
    """
    del air  # cached in the state
    return state.supply_factor


def nozzle_temperature_k(state: AirState, air: AirParams):
    """Stagnation temperature at the nozzles, K: room temperature, or with
    ``thermal`` the tank's less the regulator's Joule-Thomson drop."""
    if not air.thermal:
        return jnp.broadcast_to(air.ambient_temperature_k, state.pressure_bar.shape)
    p_out = thruster_supply_bar(state.pressure_bar, air)
    return state.temperature_k - gas.joule_thomson_drop_k(state.pressure_bar, p_out, state.temperature_k)


def thruster_flow_per_newton(state: AirState, air: AirParams):
    """Mass flow of open valves per newton of their *full-supply* thrust, kg/(N s).

    ``1 / exhaust_velocity_m_s`` at the set point and room temperature; below
    the set point it follows the nozzle's mass flux, and it goes as
    ``1 / sqrt(T0)`` of the stagnation temperature.
    """
    return _flow_per_newton(state, air, state.flux_factor)


def _flow_per_newton(state: AirState, air: AirParams, flux_ratio):
    flux = flux_ratio
    if air.thermal:
        flux = flux * jnp.sqrt(air.ambient_temperature_k / nozzle_temperature_k(state, air))
    return flux / air.exhaust_velocity_m_s


# --- one substep -------------------------------------------------------------


def _kahan_draw(state: AirState, amount):
    """Subtract ``amount`` (within ``[0, tank mass]``) from the compensated sum."""
    y = -amount - state.compensation_kg
    t = state.mass_kg + y
    comp = (t - state.mass_kg) - y
    return t, comp


def _temperature_after(state: AirState, air: AirParams, drawn_kg, dt_s):
    """Tank temperature after drawing ``drawn_kg`` over ``dt_s`` (thermal tank).

    Energy of the open system, internal energy ``u = cv T + U(rho)``
    (``formation.gas.residual_energy_slope_j_kg``): the gas left behind does
    the flow work ``p / rho = Z R T`` per kilogram pushed out, expands (``U``
    rises as ``rho`` falls) and receives the wall's heat ``h A (T_wall - T)``:
    ``m cv dT = -(Z R T - rho U'(rho)) dm_out + h A (T_wall - T) dt``. With no
    heat this is the isentrope of the reference equation of state to 3.4 K
    from 200 down to 8 bar (``tests/test_air.py``).
    """
    m = tank_mass_kg(state)
    t = state.temperature_k
    rho = m / _volume_m3(air)
    wall = air.ambient_temperature_k
    h = gas.natural_convection_w_m2_k(rho, t, wall, air.tank_bore_m)
    heat_j = h * air.tank_wall_area_m2 * (wall - t) * dt_s
    work_j_kg = _z(rho, t, air) * air.gas_constant_j_kg_k * t
    if air.real_gas:
        work_j_kg = work_j_kg - gas.residual_energy_slope_j_kg(rho, air.gas_constant_j_kg_k)
    work_j = work_j_kg * drawn_kg
    return t + (heat_j - work_j) / (m * air.gas_cv_j_kg_k)


def substep(state: AirState, air: AirParams, thrust_full_n, dt_s, index=None) -> tuple[AirState, AirStep]:
    """Advance one slider's air system by one propagation substep.

    The flows are those of the supply at the substep's start (explicit Euler,
    as the slider's thrust), the draw is clipped so that the tank stays at or
    above ambient pressure, then the temperature (``thermal``) and the cached
    pressure are updated.

    Args:
        state: the tank at the substep's start.
        air: the slider's air parameters.
        thrust_full_n: the total thrust the valves open in this substep would
            deliver at full supply (the set point), N: the sum over open valves
            of their thrust including hardware scale and noise; 0 when none is
            open.
        dt_s: the substep length, s.
        index: optional unbatched int32, the substep's index in its loop
            (``formation.buffered``: the new pressure computed once under a
            large ``vmap``; the same values).

    Returns:
        The tank after the substep, and the :class:`AirStep`: the thrust scale
        of this substep (the delivered thrust is ``supply_factor`` times the
        full-supply thrust), the air drawn, and the pressure and lift after.
    """
    pressure = state.pressure_bar
    supply = state.supply_factor
    rate = bearing_flow_kg_s(pressure, air) + thrust_full_n * _flow_per_newton(state, air, state.flux_factor)
    want = jnp.maximum(rate * dt_s, 0.0)
    mass = tank_mass_kg(state)
    if air.thermal:
        # The floor is the mass at ambient pressure at the temperature the
        # gas would reach: drawing less only warms it more, so the tank ends
        # at or above ambient.
        t_want = _temperature_after(state, air, want, dt_s)
        used = jnp.clip(want, 0.0, jnp.maximum(mass - _floor_mass_kg(air, t_want), 0.0))
        temperature = _temperature_after(state, air, used, dt_s)
    else:
        used = jnp.clip(want, 0.0, jnp.maximum(mass - _floor_mass_kg(air, air.ambient_temperature_k), 0.0))
        temperature = state.temperature_k
    m_new, comp = _kahan_draw(state, used)
    new = _cached(m_new, comp, temperature, air, _substep_ratios, index)
    return new, AirStep(supply_factor=supply, used_kg=used, pressure_bar=new.pressure_bar, lifted=lifted(new.pressure_bar, air))


def draw(state: AirState, amount_kg, air: AirParams) -> AirState:
    """Remove ``amount_kg`` (>= 0) from an isothermal tank, compensated, never
    below ambient pressure; the cached pressure follows."""
    floor = _floor_mass_kg(air, state.temperature_k)
    amount = jnp.clip(amount_kg, 0.0, jnp.maximum(tank_mass_kg(state) - floor, 0.0))
    m, comp = _kahan_draw(state, amount)
    return _cached(m, comp, state.temperature_k, air)


def flight_time_s(air: AirParams, initial_bar: float, mean_open_thrust_n: float, dt_s: float = 0.01) -> float:
    """Flight time (until the slider grounds) for a steady mean thruster use, s.

    :func:`substep` with a constant full-supply thrust ``mean_open_thrust_n``
    (e.g. 0.3 x 0.7 N for "one valve open 30 % of the time"), from
    ``initial_bar`` (absolute) until the bearings no longer lift; the steady
    counterpart of the trial (``docs/air.md``).
    """
    s0 = initial_air(initial_bar, air)
    thrust = jnp.asarray(mean_open_thrust_n, s0.mass_kg.dtype)

    def cond(c):
        s, k = c
        return lifted(s.pressure_bar, air) & (k < 10**8)

    def body(c):
        s, k = c
        return substep(s, air, thrust, dt_s)[0], k + 1

    _, k = jax.jit(lambda s: jax.lax.while_loop(cond, body, (s, jnp.asarray(0, jnp.int32))))(s0)
    return float(k) * dt_s
