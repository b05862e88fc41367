"""The air system of one slider: tank, regulators, bearings and thruster flow.

Model (``docs/air.md``; DESIGN "Air"):

* Tank: isothermal gas, ``p V = Z(p) m R T`` with ``Z(p) = 1 + k p`` (p in bar).
* Bearing branch (regulator at ``bearing_set_bar``): a steady mass flow while the
  tank holds at least the set point. Below it the bearings lose their film, the
  slider is *grounded*, and the flow falls in proportion to the tank pressure.
* Thruster branch (regulator at ``thruster_set_bar``): full thrust at or above
  the set point; below it the nozzle's chamber pressure follows the tank, and
  thrust (and its mass flow) fall in proportion ``p / thruster_set_bar``.
* An open thruster producing thrust ``T`` uses ``T / c`` kg/s.

Float32: one substep draws about 1e-8 kg from about 0.3 kg, under float32's
resolution of that sum (ulp 3e-8). The tank mass is therefore carried with a
Kahan compensation term, so float32 and float64 fly the same flight.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from formation.params import AirParams
from formation.pytree import pytree_dataclass

_PA_PER_BAR = 1.0e5
_M3_PER_L = 1.0e-3


@pytree_dataclass
class AirState:
    """Tank contents of one slider.

    Attributes:
        mass_kg: tank air mass, kg (the running Kahan sum).
        compensation_kg: Kahan compensation; the true mass is
            ``mass_kg - compensation_kg`` (see :func:`tank_mass_kg`).
        pressure_bar: tank pressure, bar absolute, a cache of the gas law at
            ``mass_kg`` and ``temperature_k``, kept up to date by
            :func:`initial_air` and :func:`substep`. Read it (or
            :func:`tank_pressure_bar`) instead of recomputing the gas law.
        temperature_k: tank gas temperature, K (constant when isothermal).
    """

    mass_kg: jnp.ndarray
    compensation_kg: jnp.ndarray
    pressure_bar: jnp.ndarray
    temperature_k: jnp.ndarray


@pytree_dataclass
class AirStep:
    """What the air system did in one substep (:func:`substep`).

    Attributes:
        supply_factor: the thrust scale of this substep, in [0, 1]: the thrust
            an open valve delivers over its thrust at full supply, from the
            supply at the substep's *start* (the same as
            :func:`supply_factor` of the state passed in).
        used_kg: air drawn from the tank over the substep, kg (>= 0).
        pressure_bar: tank pressure after the substep, bar absolute.
        lifted: bool, whether the bearings hold the slider off the table after
            the substep.
    """

    supply_factor: jnp.ndarray
    used_kg: jnp.ndarray
    pressure_bar: jnp.ndarray
    lifted: jnp.ndarray


def _rt_over_v(air: AirParams) -> jnp.ndarray:
    """R T / V in bar per kg."""
    return air.gas_constant_j_kg_k * air.gas_temperature_k / (air.tank_volume_l * _M3_PER_L) / _PA_PER_BAR


def mass_from_pressure(pressure_bar, air: AirParams):
    """Tank air mass at a pressure, kg: ``m = p / (Z(p) R T / V)``."""
    z = 1.0 + air.compressibility_per_bar * pressure_bar
    return pressure_bar / (z * _rt_over_v(air))


def pressure_from_mass(mass_kg, air: AirParams):
    """Tank pressure of a mass, bar: inverts ``p / Z(p) = m R T / V``."""
    q = mass_kg * _rt_over_v(air)
    return q / (1.0 - air.compressibility_per_bar * q)


def initial_air(pressure_bar, air: AirParams) -> AirState:
    """A tank filled to ``pressure_bar`` (absolute)."""
    dtype = air.tank_volume_l.dtype
    p = jnp.asarray(pressure_bar, dtype)
    m = jnp.asarray(mass_from_pressure(p, air), dtype)
    return AirState(
        mass_kg=m,
        compensation_kg=jnp.zeros_like(m),
        pressure_bar=jnp.asarray(pressure_from_mass(m, air), dtype),
        temperature_k=jnp.broadcast_to(air.gas_temperature_k, m.shape).astype(dtype),
    )


def tank_mass_kg(state: AirState) -> jnp.ndarray:
    """Best estimate of the tank mass, kg."""
    return state.mass_kg - state.compensation_kg


def tank_pressure_bar(state: AirState, air: AirParams | None = None) -> jnp.ndarray:
    """Tank pressure, bar absolute (the cached ``state.pressure_bar``)."""
    del air  # kept for callers that pass it; the pressure is cached in the state
    return state.pressure_bar


def thrust_supply_factor(pressure_bar, air: AirParams):
    """Fraction of full thrust the thruster regulator can deliver, in [0, 1]."""
    return jnp.clip(pressure_bar / air.thruster_set_bar, 0.0, 1.0)


def supply_factor(state: AirState, air: AirParams) -> jnp.ndarray:
    """The thrust scale of a substep that starts from ``state``, in [0, 1].

    Cheap (reads the cached pressure); :func:`substep` reports the same value
    as ``AirStep.supply_factor``.
    """
    return thrust_supply_factor(state.pressure_bar, air)


def lifted(pressure_bar, air: AirParams):
    """Whether the bearings hold the slider off the table at a tank pressure."""
    return pressure_bar >= air.bearing_set_bar


def bearing_flow_kg_s(pressure_bar, air: AirParams):
    """Mass flow of the bearings, kg/s: steady while regulated, then falling."""
    return air.bearing_flow_kg_s * jnp.clip(pressure_bar / air.bearing_set_bar, 0.0, 1.0)


def draw(state: AirState, amount_kg: jnp.ndarray, air: AirParams | None = None) -> AirState:
    """Remove ``amount_kg`` (>= 0) from the tank, compensated, never below zero.

    With ``air`` given, the cached pressure is updated; without, it is left as
    it was (the caller must then not read it).
    """
    return _draw(state, amount_kg, air)[0]


def _draw(state: AirState, amount_kg, air: AirParams | None):
    """:func:`draw`, also returning the amount actually drawn, kg."""
    available = tank_mass_kg(state)
    amount = jnp.clip(amount_kg, 0.0, available)
    # Kahan summation of -amount into mass_kg.
    y = -amount - state.compensation_kg
    t = state.mass_kg + y
    comp = (t - state.mass_kg) - y
    empty = amount >= available
    out = state.replace(
        mass_kg=jnp.where(empty, jnp.zeros_like(t), t),
        compensation_kg=jnp.where(empty, jnp.zeros_like(comp), comp),
    )
    if air is not None:
        out = out.replace(pressure_bar=pressure_from_mass(tank_mass_kg(out), air))
    return out, amount


def substep(state: AirState, air: AirParams, thrust_full_n, dt_s) -> tuple[AirState, AirStep]:
    """Advance one slider's air system by one propagation substep.

    The one home of the per-substep air physics: the world step and
    :func:`formation.slider.substep` both call it.

    Args:
        state: the tank at the substep's start.
        air: the slider's air parameters.
        thrust_full_n: the total thrust the valves open in this substep would
            deliver at full supply, N (sum over open valves of their thrust
            including hardware scale and noise; 0 when none is open).
        dt_s: the substep length, s.

    Returns:
        The tank after the substep, and the :class:`AirStep`: the thrust scale
        of this substep (the delivered thrust is ``supply_factor`` times the
        full-supply thrust), the air drawn, and the pressure and lift after.
    """
    pressure = state.pressure_bar
    supply = thrust_supply_factor(pressure, air)
    used = (bearing_flow_kg_s(pressure, air) + supply * thrust_full_n / air.exhaust_velocity_m_s) * dt_s
    new, used = _draw(state, used, air)
    return new, AirStep(supply_factor=supply, used_kg=used, pressure_bar=new.pressure_bar, lifted=lifted(new.pressure_bar, air))


def flight_time_s(air: AirParams, initial_bar: float, mean_open_thrust_n: float, dt_s: float = 0.01) -> float:
    """Flight time (until the slider grounds) for a steady mean thruster use.

    A float64 NumPy integration of the same model, used to calibrate the bearing
    flow and as a reference for the simulated trial (``docs/air.md``).

    Args:
        air: air parameters (scalars).
        initial_bar: initial tank pressure, bar absolute.
        mean_open_thrust_n: time-averaged thrust of the open valves at full
            supply, N (e.g. 0.3 x 0.7 N for "one valve open 30 % of the time").
        dt_s: integration step, s.

    Returns:
        Seconds until the tank falls below the bearing set point.
    """
    a = {k: float(np.asarray(v)) for k, v in vars(air).items()}
    rtv = a["gas_constant_j_kg_k"] * a["gas_temperature_k"] / (a["tank_volume_l"] * _M3_PER_L) / _PA_PER_BAR
    k = a["compressibility_per_bar"]
    m = initial_bar / ((1.0 + k * initial_bar) * rtv)
    t = 0.0
    while True:
        q = m * rtv
        p = q / (1.0 - k * q)
        if p < a["bearing_set_bar"]:
            return t
        thrust = mean_open_thrust_n * min(p / a["thruster_set_bar"], 1.0)
        m -= (a["bearing_flow_kg_s"] + thrust / a["exhaust_velocity_m_s"]) * dt_s
        t += dt_s
        if t > 1.0e6:
            raise ValueError("flight does not end: no air is drawn")
