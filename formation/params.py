"""Parameters of one Slider, with the paper's values as defaults.

Every default names its source. "Paper" is Sec./Table of
``shared/seeds/000_076b08b32cebfe81.txt`` (the Slider platform paper); "DESIGN"
is an erratum or modelling choice recorded in ``docs/model.md``.

Three kinds of object live here (see ``docs/conventions.md``):

* :class:`Timing` is *static* configuration: it fixes array shapes (substeps per
  control step) and is hashed into ``jit``.
* :class:`PlatformParams`, :class:`ThrusterParams`, :class:`AirParams` are
  pytrees of arrays: they can be batched and dispersed in Monte Carlo.
* :class:`SliderParams` bundles them.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from formation.pytree import pytree_dataclass, static_field

# Paper, Table "Position and orientation of individual thruster" (mm, deg),
# with DESIGN erratum 1: T7 sits at (195, 140), not (195, -140).
PAPER_THRUSTER_POSITIONS_MM = (
    (195.0, -140.0),
    (140.0, -195.0),
    (-195.0, -140.0),
    (-140.0, -195.0),
    (-195.0, 140.0),
    (-140.0, 195.0),
    (195.0, 140.0),  # erratum 1 (paper prints (195, -140), the same point as T1)
    (140.0, 195.0),
)
# Direction each nozzle points (the exhaust), DESIGN erratum 2: the force on the
# slider is opposite to it.
PAPER_NOZZLE_ANGLES_DEG = (0.0, 270.0, 180.0, 270.0, 180.0, 90.0, 0.0, 90.0)
#: Thrusters per slider in the paper's layout (numbered 1..8 in scenario files).
PAPER_N_THRUSTERS = len(PAPER_THRUSTER_POSITIONS_MM)
PAPER_MAX_THRUST_N = 0.7  # Paper, Sec. "Actuation Mechanism" and Table: T_ub
PAPER_MASS_KG = 4.436  # Paper, Table "System parameters"
PAPER_INERTIA_KG_M2 = 1.092  # Paper, Table "System parameters" (DESIGN erratum 4)
PAPER_DIAMETER_M = 0.350  # Paper, Sec. "Structural Design": about 350 mm
#: How a magnitude command becomes thrust (``formation.pwm``, ``docs/model.md``):
#: "pwm" opens each valve for the rounded duty of every period (the paper's
#: hardware); "average" delivers the period-average thrust continuously (smooth
#: in the command, for gradients).
ACTUATION_MODES = ("pwm", "average")


@dataclasses.dataclass(frozen=True)
class Timing:
    """Static time grid of the simulation (hashable; fixes shapes).

    Attributes:
        control_dt_s: zero-order-hold period of a command. Paper: 0.5 s.
        substep_dt_s: RK4 propagation step. Paper: 0.01 s.
        pwm_period_s: PWM period. Paper: 10 Hz, so 0.1 s.
        min_on_time_s: shortest valve opening; also the PWM quantum. Paper: 10 ms.
        actuation: one of ``ACTUATION_MODES``. ``"pwm"`` (default): the paper's
            on/off valves, rounded to the quantum. ``"average"``: each valve
            delivers ``magnitude / max_thrust`` of its thrust continuously (the
            PWM period's average, no rounding, no minimum on-time), so the
            thrust is differentiable in the command (``docs/model.md``).
    """

    control_dt_s: float = 0.5
    substep_dt_s: float = 0.01
    pwm_period_s: float = 0.1
    min_on_time_s: float = 0.01
    actuation: str = "pwm"

    def __post_init__(self) -> None:
        if self.actuation not in ACTUATION_MODES:
            raise ValueError(f"Timing.actuation must be one of {ACTUATION_MODES}, got {self.actuation!r}")
        for name in ("control_dt_s", "substep_dt_s", "pwm_period_s", "min_on_time_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"Timing.{name} must be a positive number, got {value!r}")
        _whole(self.control_dt_s, self.substep_dt_s, "control_dt_s", "substep_dt_s")
        _whole(self.pwm_period_s, self.substep_dt_s, "pwm_period_s", "substep_dt_s")
        _whole(self.min_on_time_s, self.substep_dt_s, "min_on_time_s", "substep_dt_s")
        if self.min_on_time_s > self.pwm_period_s:
            raise ValueError(
                f"Timing.min_on_time_s={self.min_on_time_s} exceeds pwm_period_s={self.pwm_period_s}"
            )

    @property
    def substeps_per_control(self) -> int:
        return round(self.control_dt_s / self.substep_dt_s)

    @property
    def substeps_per_period(self) -> int:
        return round(self.pwm_period_s / self.substep_dt_s)

    @property
    def min_on_substeps(self) -> int:
        return round(self.min_on_time_s / self.substep_dt_s)


def _whole(big: float, small: float, big_name: str, small_name: str) -> None:
    ratio = big / small
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ValueError(f"Timing.{big_name}={big} must be a whole multiple of {small_name}={small}")


@pytree_dataclass
class PlatformParams:
    """Rigid-body parameters of one slider.

    Attributes:
        mass_kg: mass. Paper: 4.436 kg.
        inertia_kg_m2: yaw moment of inertia. Paper: 1.092 kg m^2 (about 16 times
            a uniform disc of the same mass and size; DESIGN erratum 4).
        radius_m: radius of the disc used for contacts. Paper: about 350 mm diameter.
    """

    mass_kg: jnp.ndarray
    inertia_kg_m2: jnp.ndarray
    radius_m: jnp.ndarray


@pytree_dataclass
class ThrusterParams:
    """Thruster layout of one slider, ``N`` thrusters, plus their hardware errors.

    The nominal layout (``position_m``, ``nozzle_angle_rad``, ``max_thrust_n``) is
    what an allocator knows. The actual hardware departs from it by
    ``thrust_scale``, ``misalignment_rad`` and ``com_offset_m``, and by faults.

    Attributes:
        position_m: ``(N, 2)`` nozzle positions in the body frame, m.
        nozzle_angle_rad: ``(N,)`` direction the exhaust points from X_B; the force
            on the slider is opposite (DESIGN erratum 2).
        max_thrust_n: ``(N,)`` thrust when open at full supply pressure. Paper: 0.7 N.
        thrust_scale: ``(N,)`` actual / nominal thrust magnitude (1 = nominal).
        misalignment_rad: ``(N,)`` actual minus nominal nozzle angle.
        com_offset_m: ``(2,)`` body-frame position of the centre of mass relative
            to the geometric centre the nozzle positions are measured from, m.
            Default 0: the paper places the thrusters relative to the geometric
            centre and assumes the centre of mass there (``docs/model.md``).
        stuck_closed: ``(N,)`` bool, the valve never opens.
        stuck_open: ``(N,)`` bool, the valve is always open (wins over stuck_closed).
        fault_start_s: ``(N,)`` simulated time from which a thruster's fault
            (``stuck_closed`` / ``stuck_open``) acts, s. Default 0: from the
            start of the run (``docs/scenarios.md``, "Faults"); before it the
            valve works. Applied by the world's step
            (:func:`formation.pwm.faults_begun`); the one-slider functions of
            :mod:`formation.slider` have no clock and apply faults from t = 0.
    """

    position_m: jnp.ndarray
    nozzle_angle_rad: jnp.ndarray
    max_thrust_n: jnp.ndarray
    thrust_scale: jnp.ndarray
    misalignment_rad: jnp.ndarray
    com_offset_m: jnp.ndarray
    stuck_closed: jnp.ndarray
    stuck_open: jnp.ndarray
    fault_start_s: jnp.ndarray

    @property
    def count(self) -> int:
        return self.max_thrust_n.shape[-1]


@pytree_dataclass
class AirParams:
    """Pneumatics of one slider (see ``docs/air.md`` for the model and calibration).

    One pressure convention throughout: tank and flow pressures are absolute
    (``tank_pressure_bar``, ``ambient_pressure_bar``); the regulator set points
    and the lift threshold are gauge, as the hardware's regulators set them
    (``*_bar_gauge``).

    Attributes:
        tank_volume_l: tank volume. Paper, Sec. "Air Management System": 1.2 L.
        tank_rating_bar: the tank's rated pressure. Paper: 300 bar.
        ambient_pressure_bar: room pressure, absolute. ISO 2533 standard
            atmosphere: 1.01325 bar.
        ambient_temperature_k: room and fill temperature. DESIGN: 293.15 K.
            The isothermal tank stays at it; it is the wall temperature of the
            thermal tank.
        gas_constant_j_kg_k: specific gas constant of air, 287.05 J/(kg K)
            (Lemmon et al. 2000: 287.049).
        heat_capacity_ratio: ``gamma`` of air for the nozzle flow, 1.4.
        gas_cv_j_kg_k: ideal-gas isochoric heat capacity of the tank gas
            (thermal tank; the real-gas part of the internal energy is in
            ``formation.gas``). Air at 293 K: 717.6 J/(kg K) (Lemmon et al. 2000).
        tank_wall_area_m2: inside area of the tank wall (thermal tank). A 1.2 L
            cylinder of 100 mm bore with hemispherical ends: 0.058 m^2
            (``docs/air.md``).
        tank_bore_m: inside diameter, the length of the natural-convection
            correlation (thermal tank). 0.100 m (``docs/air.md``).
        bearing_set_bar_gauge: bearing regulator set point. Paper, Sec.
            "Initial Test": 5 bar (gauge, as the Festo MS2-LR sets it).
        thruster_set_bar_gauge: thruster regulator set point. Paper: 7 bar.
        lift_min_bar_gauge: bearing supply below which the film no longer
            carries the slider: it grounds. DESIGN: the bearing set point (the
            flight ends when its regulator drops out; ``docs/air.md``).
        bearing_flow_kg_s: mass flow of the three bearings at their set point.
            Calibrated to the paper's initial trial (``docs/air.md``).
        exhaust_velocity_m_s: effective exhaust velocity ``c`` at the thruster
            set point and a stagnation temperature of ``ambient_temperature_k``:
            an open thruster there uses ``T / c`` kg/s. 0.9 x the ideal
            converging nozzle from 7 bar gauge into 1 atm at 293.15 K
            (``docs/air.md``).
        thermal: static; ``False`` (default): isothermal tank, nozzles fed at
            room temperature. ``True``: tank blowdown with wall heat transfer,
            Joule-Thomson cooling across the thruster regulator.
        real_gas: static; ``True`` (default): ``Z(rho, T)`` of air
            (``formation.gas``). ``False``: ideal gas (``Z = 1``).
    """

    tank_volume_l: jnp.ndarray
    tank_rating_bar: jnp.ndarray
    ambient_pressure_bar: jnp.ndarray
    ambient_temperature_k: jnp.ndarray
    gas_constant_j_kg_k: jnp.ndarray
    heat_capacity_ratio: jnp.ndarray
    gas_cv_j_kg_k: jnp.ndarray
    tank_wall_area_m2: jnp.ndarray
    tank_bore_m: jnp.ndarray
    bearing_set_bar_gauge: jnp.ndarray
    thruster_set_bar_gauge: jnp.ndarray
    lift_min_bar_gauge: jnp.ndarray
    bearing_flow_kg_s: jnp.ndarray
    exhaust_velocity_m_s: jnp.ndarray
    thermal: bool = static_field(default=False)
    real_gas: bool = static_field(default=True)


# Calibrated in docs/air.md (script: docs/scripts/calibrate_air.py):
# 200 bar gauge, thrusters open 30 % of the flight (one-valve equivalent), 7 min flight.
CALIBRATED_BEARING_FLOW_KG_S = 1.61769e-4
NOZZLE_EFFICIENCY = 0.9  # DESIGN: losses of a small 3D-printed nozzle (docs/air.md)
AMBIENT_PRESSURE_BAR = 1.01325  # ISO 2533
AMBIENT_TEMPERATURE_K = 293.15  # DESIGN
# 0.9 x formation.gas.ideal_exhaust_velocity_m_s(8.01325, 1.01325, 293.15, 1.4,
# 287.05) = 0.9 x 483.562 m/s (tests/test_air.py recomputes it).
DEFAULT_EXHAUST_VELOCITY_M_S = 435.2062


@pytree_dataclass
class SliderParams:
    """Everything that defines one slider. Batch it by giving leaves leading axes.

    Attributes:
        platform: rigid body.
        thrusters: layout and hardware errors.
        air: pneumatics.
        timing: static time grid.
    """

    platform: PlatformParams
    thrusters: ThrusterParams
    air: AirParams
    timing: Timing = static_field(default=Timing())

    @property
    def dtype(self):
        return self.platform.mass_kg.dtype


def paper_thrusters(dtype=jnp.float32) -> ThrusterParams:
    """The paper's eight-thruster layout with the DESIGN errata applied."""
    pos = np.asarray(PAPER_THRUSTER_POSITIONS_MM) / 1000.0
    ang = np.deg2rad(np.asarray(PAPER_NOZZLE_ANGLES_DEG))
    return thrusters_from_layout(pos, ang, PAPER_MAX_THRUST_N, dtype=dtype)


def thrusters_from_layout(position_m, nozzle_angle_rad, max_thrust_n=PAPER_MAX_THRUST_N, *, dtype=jnp.float32) -> ThrusterParams:
    """A fault-free, perfectly aligned layout of any ``N`` thrusters.

    Args:
        position_m: ``(N, 2)`` body-frame nozzle positions, m.
        nozzle_angle_rad: ``(N,)`` exhaust directions, rad.
        max_thrust_n: scalar or ``(N,)``, N.
        dtype: float dtype of the leaves.
    """
    pos = np.asarray(position_m, dtype=np.float64)
    ang = np.asarray(nozzle_angle_rad, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"position_m must have shape (N, 2), got {pos.shape}")
    if ang.shape != (pos.shape[0],):
        raise ValueError(f"nozzle_angle_rad must have shape ({pos.shape[0]},), got {ang.shape}")
    n = pos.shape[0]
    tmax = np.broadcast_to(np.asarray(max_thrust_n, dtype=np.float64), (n,))
    if np.any(~np.isfinite(tmax)) or np.any(tmax <= 0):
        raise ValueError(f"max_thrust_n must be positive and finite, got {tmax}")
    return ThrusterParams(
        position_m=jnp.asarray(pos, dtype),
        nozzle_angle_rad=jnp.asarray(ang, dtype),
        max_thrust_n=jnp.asarray(tmax, dtype),
        thrust_scale=jnp.ones((n,), dtype),
        misalignment_rad=jnp.zeros((n,), dtype),
        com_offset_m=jnp.zeros((2,), dtype),
        stuck_closed=jnp.zeros((n,), bool),
        stuck_open=jnp.zeros((n,), bool),
        fault_start_s=jnp.zeros((n,), dtype),
    )


def default_air(dtype=jnp.float32, *, thermal: bool = False) -> AirParams:
    """The paper's air system with the calibrated bearing flow.

    Args:
        dtype: float dtype of the leaves.
        thermal: the thermal tank and regulator model (``AirParams.thermal``).
    """
    f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return AirParams(
        tank_volume_l=f(1.2),
        tank_rating_bar=f(300.0),
        ambient_pressure_bar=f(AMBIENT_PRESSURE_BAR),
        ambient_temperature_k=f(AMBIENT_TEMPERATURE_K),
        gas_constant_j_kg_k=f(287.05),
        heat_capacity_ratio=f(1.4),
        gas_cv_j_kg_k=f(717.6),
        tank_wall_area_m2=f(0.058),
        tank_bore_m=f(0.100),
        bearing_set_bar_gauge=f(5.0),
        thruster_set_bar_gauge=f(7.0),
        lift_min_bar_gauge=f(5.0),
        bearing_flow_kg_s=f(CALIBRATED_BEARING_FLOW_KG_S),
        exhaust_velocity_m_s=f(DEFAULT_EXHAUST_VELOCITY_M_S),
        thermal=thermal,
    )


def default_platform(dtype=jnp.float32) -> PlatformParams:
    """The paper's rigid body."""
    return PlatformParams(
        mass_kg=jnp.asarray(PAPER_MASS_KG, dtype),
        inertia_kg_m2=jnp.asarray(PAPER_INERTIA_KG_M2, dtype),
        radius_m=jnp.asarray(PAPER_DIAMETER_M / 2, dtype),
    )


def default_params(dtype=jnp.float32, timing: Timing | None = None) -> SliderParams:
    """The paper's Slider: platform, eight thrusters (errata applied), air system.

    Args:
        dtype: ``jnp.float32`` (default) or ``jnp.float64`` (needs
            ``jax.config.update("jax_enable_x64", True)``).
        timing: the time grid; the paper's by default.
    """
    return SliderParams(
        platform=default_platform(dtype),
        thrusters=paper_thrusters(dtype),
        air=default_air(dtype),
        timing=timing or Timing(),
    )
