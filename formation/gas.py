"""Properties of air and of its flow through a nozzle, for the air system.

Promises:

* :func:`compressibility` is the compressibility factor ``Z(rho, T)`` of dry
  air as a density virial series fitted to the reference equation of state of
  Lemmon et al. (2000) (``docs/air.md``, "Real gas"): within 0.25 % of it from
  1 to 305 bar and 230 to 305 K, within 0.07 % at 293 K.
* :func:`joule_thomson_drop_k` is the temperature drop of air throttled
  (isenthalpically, as in a pressure regulator) between two pressures, fitted
  to the same equation of state: within 1.3 K from 9 to 300 bar inlet, 230 to
  300 K, into 8 bar.
* :func:`nozzle_thrust_per_area` and :func:`nozzle_mass_flux` are the ideal
  quasi-1D flow of a converging (sonic) nozzle from stagnation pressure ``p0``
  into ambient ``pa``: choked above the critical pressure ratio, unchoked (exit
  at ambient pressure) below it, continuous (value and slope) at the switch,
  and zero at ``p0 = pa``.
* :func:`natural_convection_w_m2_k` is the heat transfer coefficient of the
  gas to the tank wall (natural convection in a closed cylinder).

All functions are elementwise ``jax.numpy`` (they accept NumPy scalars too),
finite with finite derivatives everywhere in their domain (square roots and
powers are guarded at zero). Pressures are absolute, in bar.
"""

from __future__ import annotations

import jax.numpy as jnp

PA_PER_BAR = 1.0e5
GRAVITY_M_S2 = 9.80665  # standard gravity

#: Reference temperature of the fits, K.
FIT_TEMPERATURE_K = 293.15
#: Z(rho, T) = 1 + sum_k (a_k + b_k x) rho^k, x = T_fit / T - 1, rho in kg/m^3.
#: Least-squares fit (docs/air.md) to Lemmon, Jacobsen, Penoncello & Friend,
#: "Thermodynamic properties of air and mixtures of nitrogen, argon and
#: oxygen from 60 to 2000 K at pressures to 2000 MPa", J. Phys. Chem. Ref. Data
#: 29, 331 (2000), evaluated with CoolProp 8.0.0 on 1-305 bar x 230-305 K.
Z_VIRIAL = (
    (-2.71349402e-04, -2.07609518e-03),  # per kg/m^3
    (1.18147852e-06, 3.06294483e-07),  # per (kg/m^3)^2
    (2.05686740e-09, 3.04529745e-10),  # per (kg/m^3)^3
)
#: Isenthalpic drop T_in - T_out = (T_fit / T_in)^2 * [F(p_in) - F(p_out)],
#: F(p) = c1 p + c2 p^2 + c3 p^3 (bar, K); fitted to the same equation of state.
#: Its slope dF/dp is the Joule-Thomson coefficient at T_fit: 0.24 K/bar near
#: ambient, 0.09 K/bar at 200 bar.
JOULE_THOMSON = (2.45377872e-01, -2.63012039e-04, -2.37674510e-07)

#: Natural convection in a closed cylinder, Nu_d = 0.104 Ra_d^0.352: the free
#: convection term of the correlation of Woodfield, Monde & Mitsutake, J.
#: Thermal Sci. Tech. 2, 180 (2007) for gas in high-pressure vessels.
NATURAL_CONVECTION = (0.104, 0.352)
#: Transport properties of air for the Rayleigh number, at 100 bar and 293 K
#: (mid-flight; Lemmon et al. 2000 and Lemmon & Jacobsen 2004 via CoolProp):
#: conductivity W/(m K), viscosity Pa s, isobaric heat capacity J/(kg K).
CONVECTION_PROPERTIES = (0.0308, 2.04e-5, 1173.0)


def _safe_sqrt(x):
    """sqrt(max(x, 0)) with a finite derivative at 0 (where it is 0)."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def compressibility(density_kg_m3, temperature_k):
    """Compressibility factor ``Z = p / (rho R T)`` of air (see module)."""
    x = FIT_TEMPERATURE_K / temperature_k - 1.0
    (a1, b1), (a2, b2), (a3, b3) = Z_VIRIAL
    rho = density_kg_m3
    return 1.0 + rho * ((a1 + b1 * x) + rho * ((a2 + b2 * x) + rho * (a3 + b3 * x)))


def residual_energy_slope_j_kg(density_kg_m3, gas_constant_j_kg_k):
    """``rho dU/drho`` of the residual internal energy of air, J/kg.

    With ``Z`` linear in ``1 / T`` at fixed density, ``u(rho, T) = cv0 T + U(rho)``
    with ``U(rho) = R T_fit sum_k b_k rho^k / k`` (``u_res = -R T^2 int dZ/dT drho /
    rho``), independent of temperature: air at 200 bar holds about 39 kJ/kg
    less internal energy than the ideal gas at the same temperature.
    """
    rho = density_kg_m3
    (_, b1), (_, b2), (_, b3) = Z_VIRIAL
    return gas_constant_j_kg_k * FIT_TEMPERATURE_K * rho * (b1 + rho * (b2 + rho * b3))


def joule_thomson_drop_k(p_in_bar, p_out_bar, temperature_in_k):
    """Temperature drop of air throttled from ``p_in`` to ``p_out`` (>= 0 for p_in >= p_out)."""
    c1, c2, c3 = JOULE_THOMSON

    def f(p):
        return p * (c1 + p * (c2 + p * c3))

    return (FIT_TEMPERATURE_K / temperature_in_k) ** 2 * (f(p_in_bar) - f(p_out_bar))


def critical_pressure_ratio(gamma):
    """``pa / p0`` below which a converging nozzle chokes (0.528 for air)."""
    return (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))


def _critical(gamma):
    """``(base, w, crit)`` of a converging nozzle: ``base = 2 / (gamma + 1)``,
    ``w = base^(1 / (gamma - 1))`` and the critical pressure ratio ``crit = base w``."""
    base = 2.0 / (gamma + 1.0)
    w = base ** (1.0 / (gamma - 1.0))
    return base, w, base * w


def is_choked(p0_bar, pa_bar, gamma):
    """Whether the nozzle of :func:`nozzle` is choked (``pa / p0`` at or below
    the critical ratio), as :func:`nozzle` decides it."""
    crit = _critical(gamma)[2]
    return jnp.maximum(p0_bar, pa_bar) * crit >= pa_bar


def nozzle_choked(p0_bar, pa_bar, gamma):
    """:func:`nozzle` where it is choked (:func:`is_choked`): the same
    expressions, so the same values bit for bit there, without the power of
    the pressure ratio that only the unchoked flow needs. Elsewhere not the
    nozzle's values."""
    p0 = jnp.maximum(p0_bar, pa_bar)
    base, w, crit = _critical(gamma)
    return p0 * (1.0 + gamma) * crit - pa_bar, p0 * jnp.sqrt(gamma * base) * w


def nozzle(p0_bar, pa_bar, gamma):
    """Thrust per throat area and mass flux of an ideal converging nozzle.

    Returns ``(thrust_per_area, mass_flux)``, both in bar: thrust per throat
    area (1 bar = 1e5 N/m^2), and ``mdot sqrt(R T0) / A`` (multiply by
    ``1e5 A / sqrt(R T0)`` for kg/s: at fixed pressures the mass flow goes as
    ``1 / sqrt(T0)``).

    Choked (``pa / p0`` at or below the critical ratio ``c``): sonic exit at
    ``c p0``, thrust ``A [p0 (1 + gamma) c - pa]`` (momentum plus exit
    pressure), flux ``p0 sqrt(gamma) (2 / (gamma + 1))^((gamma + 1) / (2
    (gamma - 1)))``. Unchoked: the exit is at ambient pressure, with
    ``s = (pa / p0)^((gamma - 1) / gamma)`` the exit Mach number is
    ``M^2 = 2 / (gamma - 1) (1 / s - 1)``, thrust ``gamma pa M^2 A``, flux
    ``p0 sqrt(2 gamma / (gamma - 1) (pr / s)^2 (1 - s))``. Written so that one
    power of the pressure ratio serves both (the substep's cost).
    """
    p0 = jnp.maximum(p0_bar, pa_bar)
    choked = is_choked(p0_bar, pa_bar, gamma)
    choked_thrust, choked_flux = nozzle_choked(p0_bar, pa_bar, gamma)
    pr = pa_bar / p0
    # exp(k log pr), not pr ** k: XLA's CPU power handles every sign and
    # special case and cost the world's substep 12 % more (docs/performance.md).
    s = jnp.exp(((gamma - 1.0) / gamma) * jnp.log(pr))
    mach2 = 2.0 / (gamma - 1.0) * (1.0 / s - 1.0)
    thrust = jnp.where(choked, choked_thrust, gamma * pa_bar * jnp.maximum(mach2, 0.0))
    unchoked_flux = p0 * (pr / s) * _safe_sqrt(2.0 * gamma / (gamma - 1.0) * (1.0 - s))
    flux = jnp.where(choked, choked_flux, unchoked_flux)
    return thrust, flux


def nozzle_thrust_per_area(p0_bar, pa_bar, gamma):
    """Thrust of an ideal converging nozzle per throat area, bar (:func:`nozzle`)."""
    return nozzle(p0_bar, pa_bar, gamma)[0]


def nozzle_mass_flux(p0_bar, pa_bar, gamma):
    """``mdot sqrt(R T0) / A`` of an ideal converging nozzle, bar (:func:`nozzle`)."""
    return nozzle(p0_bar, pa_bar, gamma)[1]


def ideal_exhaust_velocity_m_s(p0_bar, pa_bar, temperature_k, gamma, gas_constant_j_kg_k):
    """Thrust over mass flow of the ideal converging nozzle, m/s (483 m/s for
    air from 8.01 bar absolute at 293 K into 1 atm)."""
    return (
        nozzle_thrust_per_area(p0_bar, pa_bar, gamma)
        / nozzle_mass_flux(p0_bar, pa_bar, gamma)
        * jnp.sqrt(gas_constant_j_kg_k * temperature_k)
    )


def natural_convection_w_m2_k(density_kg_m3, temperature_k, wall_temperature_k, length_m):
    """Gas-to-wall heat transfer coefficient, W/(m^2 K): ``Nu k / d`` with
    ``Nu = 0.104 Ra^0.352`` and ``Ra = g beta |dT| d^3 rho^2 cp / (mu k)``,
    ``beta = 1 / T`` (ideal gas), the properties of :data:`CONVECTION_PROPERTIES`.
    """
    c, n = NATURAL_CONVECTION
    k, mu, cp = CONVECTION_PROPERTIES
    dt = wall_temperature_k - temperature_k
    # |dT|^n, smoothed below 1 mK so that the heat flow h dT has a finite slope at dT = 0.
    dt_abs_n = (dt * dt + 1.0e-6) ** (0.5 * n)
    ra_per_dt = GRAVITY_M_S2 / temperature_k * length_m**3 * density_kg_m3**2 * cp / (mu * k)
    return c * k / length_m * ra_per_dt**n * dt_abs_n
