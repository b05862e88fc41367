"""Parameters of one environment: a table with ``A`` sliders.

Promises:

* :class:`TableParams`, :class:`SensingParams`, :class:`DisturbanceParams` are
  pytrees of array leaves (dispersible in Monte Carlo, ``vmap``-able over
  environments).
* :class:`WorldParams` bundles them with a :class:`~formation.params.SliderParams`
  whose every leaf carries a leading agent axis ``A``, plus the *static*
  configuration that fixes shapes or branches: agent count, edge mode,
  neighbour slots, command delay (it sizes a buffer), contact passes, and
  whether per-substep traces are recorded.
* :func:`default_world_params` builds a valid default with flat keyword
  overrides; every default names its source (Paper or DESIGN, as in
  ``formation.params``; see ``docs/world.md``).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from formation.params import SliderParams, default_params
from formation.pytree import pytree_dataclass, static_field

#: Standard gravity, m/s^2 (CGPM 1901).
STANDARD_GRAVITY_M_S2 = 9.80665
#: Paper, Fig. "Kiruna facility": a 4 x 4 m epoxy-topped table.
PAPER_TABLE_SIZE_M = (4.0, 4.0)
#: The two edge models.
EDGE_MODES = ("bumper", "drop")


@pytree_dataclass
class TableParams:
    """The table: a rectangle ``[0, size_m[0]] x [0, size_m[1]]`` in the
    inertial frame (origin at a corner, paper Sec. "Mathematical model").

    Attributes:
        size_m: ``(2,)`` table extent along X and Y, m. Paper: 4 x 4 m.
        edge_restitution: coefficient of restitution of the bumper (normal
            velocity out / in), in [0, 1]. DESIGN assumption: 0.5.
        tilt_rad: angle between the table plane and the horizontal, rad.
            DESIGN: 0 (level).
        tilt_azimuth_rad: direction in the table plane, from X, that is
            *downhill*, rad.
        gravity_m_s2: gravitational acceleration, m/s^2 (9.80665).
    """

    size_m: jnp.ndarray
    edge_restitution: jnp.ndarray
    tilt_rad: jnp.ndarray
    tilt_azimuth_rad: jnp.ndarray
    gravity_m_s2: jnp.ndarray


@pytree_dataclass
class SensingParams:
    """Each slider's sensors: neighbours relative to itself, and its own state.

    Attributes:
        range_m: largest centre-to-centre distance at which a neighbour is seen,
            m. DESIGN assumption: 2 m.
        fov_rad: full angle of the field of view, centred on X_B, rad (``>= 2 pi``
            sees all around). Source: the paper's on-board PlayStation camera
            (Table A2, item 51), whose wide setting is 75 deg.
        neighbour_position_std_m: noise std of each body-frame component of a
            neighbour's relative position, m. DESIGN: 0.02.
        neighbour_heading_std_rad: noise std of the relative heading, rad. DESIGN: 0.02.
        neighbour_velocity_std_m_s: noise std of each component of the relative
            velocity, m/s. DESIGN: 0.02.
        dropout_prob: probability that an otherwise visible neighbour is missed
            in one observation (independent per pair and call). DESIGN: 0.05.
        position_std_m: noise std of each component of the own position, m. DESIGN: 0.005.
        heading_std_rad: noise std of the own heading, rad. DESIGN: 0.01.
        velocity_std_m_s: noise std of each own body-frame velocity, m/s. DESIGN: 0.01.
        yaw_rate_std_rad_s: noise std of the own yaw rate, rad/s. DESIGN: 0.01.
        pressure_std_bar: noise std of the tank pressure reading, bar. DESIGN: 1.
    """

    range_m: jnp.ndarray
    fov_rad: jnp.ndarray
    neighbour_position_std_m: jnp.ndarray
    neighbour_heading_std_rad: jnp.ndarray
    neighbour_velocity_std_m_s: jnp.ndarray
    dropout_prob: jnp.ndarray
    position_std_m: jnp.ndarray
    heading_std_rad: jnp.ndarray
    velocity_std_m_s: jnp.ndarray
    yaw_rate_std_rad_s: jnp.ndarray
    pressure_std_bar: jnp.ndarray


@pytree_dataclass
class DisturbanceParams:
    """Random disturbances of the actuation (static misalignment, scale errors
    and faults live in :class:`~formation.params.ThrusterParams`).

    Attributes:
        thrust_noise_std: relative std of each thruster's thrust magnitude, drawn
            once per thruster and control step (one firing pattern), as the
            factor ``max(0, 1 + std * n)``, ``n ~ N(0, 1)``. DESIGN: 0.05 (the
            paper's thrust calibration plot shows a few per cent undulation).

    The command delay is static (it sizes a buffer) and lives on
    :class:`WorldParams` as ``command_delay_substeps``.
    """

    thrust_noise_std: jnp.ndarray


@pytree_dataclass
class WorldParams:
    """Everything that defines one environment.

    Attributes:
        slider: ``SliderParams`` whose leaves all have a leading axis ``A``.
        table: the table.
        sensing: the sensors.
        disturbance: actuation noise.
        contact_restitution: slider-slider coefficient of restitution, in [0, 1].
            DESIGN assumption: 0.5.
        n_agents: static ``A``.
        edge_mode: static, ``"bumper"`` (reflect with ``edge_restitution``) or
            ``"drop"`` (a slider whose centre crosses an edge is lost).
        n_slots: static number of neighbour slots per observation.
        command_delay_substeps: static delay between a command and the valves,
            in whole substeps (paper: thruster delay insignificant, so 0).
        contact_passes: static number of Jacobi passes of the contact solver
            (1 resolves any two-body contact exactly; more help dense clusters).
        trace_substeps: static; if True, :class:`~formation.world.StepEvents`
            carries per-substep states and valve patterns (memory ``S x A``).
        substep_chunk: static; ``0`` builds the step's whole ``(S, A, N)``
            valve pattern once and runs the ``S`` substeps as one loop (batched
            rollouts, sweeps); ``c`` (a divisor of ``S``, ``S`` itself included)
            runs ``S / c`` blocks of ``c`` substeps, each building its own valve
            rows (``formation.world.valves.ValveCommand``): the same states bit
            for bit in ``"pwm"`` actuation, the mean thrust summed block by block.
            A layout option of the compiled program, not of the model (the
            PettingZoo adapter sets it: ``formation.env.kernels.substep_chunk``).
            DESIGN default: 0.
    """

    slider: SliderParams
    table: TableParams
    sensing: SensingParams
    disturbance: DisturbanceParams
    contact_restitution: jnp.ndarray
    n_agents: int = static_field(default=1)
    edge_mode: str = static_field(default="bumper")
    n_slots: int = static_field(default=4)
    command_delay_substeps: int = static_field(default=0)
    contact_passes: int = static_field(default=1)
    trace_substeps: bool = static_field(default=False)
    substep_chunk: int = static_field(default=0)

    def __post_init__(self) -> None:
        if self.edge_mode not in EDGE_MODES:
            raise ValueError(f"edge_mode must be one of {EDGE_MODES}, got {self.edge_mode!r}")
        for name in ("n_agents", "n_slots", "contact_passes"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"WorldParams.{name} must be a positive int, got {value!r}")
        if not (isinstance(self.substep_chunk, int) and self.substep_chunk >= 0):
            raise ValueError(f"substep_chunk must be an int >= 0, got {self.substep_chunk!r}")
        if not (isinstance(self.command_delay_substeps, int) and self.command_delay_substeps >= 0):
            raise ValueError(f"command_delay_substeps must be an int >= 0, got {self.command_delay_substeps!r}")

    @property
    def dtype(self):
        return self.slider.platform.mass_kg.dtype

    @property
    def n_thrusters(self) -> int:
        return self.slider.thrusters.max_thrust_n.shape[-1]


def tilt_accel_m_s2(table: TableParams) -> jnp.ndarray:
    """``(..., 2)`` residual gravity in the table plane, m/s^2: ``g sin(tilt)``
    along the downhill azimuth."""
    a = table.gravity_m_s2 * jnp.sin(table.tilt_rad)
    return jnp.stack([a * jnp.cos(table.tilt_azimuth_rad), a * jnp.sin(table.tilt_azimuth_rad)], axis=-1)


def agent_slider_params(slider: SliderParams, n_agents: int) -> SliderParams:
    """Give every leaf of one slider's parameters a leading agent axis.

    Args:
        slider: parameters of one slider (unbatched leaves).
        n_agents: ``A``.

    Returns:
        ``SliderParams`` with leaves of shape ``(A,) + leaf.shape`` (identical sliders).
    """
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n_agents,) + jnp.shape(x)), slider)


def default_table(dtype=jnp.float32) -> TableParams:
    """The paper's level 4 x 4 m table with a 0.5 restitution bumper."""
    f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return TableParams(
        size_m=f(PAPER_TABLE_SIZE_M),
        edge_restitution=f(0.5),
        tilt_rad=f(0.0),
        tilt_azimuth_rad=f(0.0),
        gravity_m_s2=f(STANDARD_GRAVITY_M_S2),
    )


#: The sensors' defaults, field by field of :class:`SensingParams` (its units;
#: the sources are in its docstring). The one place they are written: the
#: scenario schema shows the angles in degrees converted from these.
DEFAULT_SENSING: dict[str, float] = {
    "range_m": 2.0,
    "fov_rad": math.radians(75.0),
    "neighbour_position_std_m": 0.02,
    "neighbour_heading_std_rad": 0.02,
    "neighbour_velocity_std_m_s": 0.02,
    "dropout_prob": 0.05,
    "position_std_m": 0.005,
    "heading_std_rad": 0.01,
    "velocity_std_m_s": 0.01,
    "yaw_rate_std_rad_s": 0.01,
    "pressure_std_bar": 1.0,
}


def default_sensing(dtype=jnp.float32) -> SensingParams:
    """Sensors with the defaults listed in :class:`SensingParams` (:data:`DEFAULT_SENSING`)."""
    return SensingParams(**{k: jnp.asarray(v, dtype) for k, v in DEFAULT_SENSING.items()})


def default_disturbance(dtype=jnp.float32) -> DisturbanceParams:
    """5 % thrust-magnitude noise per firing."""
    return DisturbanceParams(thrust_noise_std=jnp.asarray(0.05, dtype))


_SUB = {"table": TableParams, "sensing": SensingParams, "disturbance": DisturbanceParams}


def default_world_params(n_agents: int, dtype=jnp.float32, *, slider: SliderParams | None = None, **overrides) -> WorldParams:
    """A default environment of ``n_agents`` paper Sliders.

    Args:
        n_agents: ``A``.
        dtype: float dtype of every leaf.
        slider: parameters of one slider (unbatched, broadcast to all agents) or
            already batched with leading axis ``A``; the paper's by default.
        **overrides: any field of :class:`WorldParams`, :class:`TableParams`,
            :class:`SensingParams` or :class:`DisturbanceParams` by its (unique)
            name, e.g. ``edge_mode="drop"``, ``size_m=(3.0, 2.0)``,
            ``fov_rad=6.3``, ``thrust_noise_std=0.0``. Array fields are cast to ``dtype``.

    Returns:
        ``WorldParams``.

    Raises:
        ValueError: on an unknown override name or a slider batched with the
            wrong leading axis.
    """
    if slider is None:
        slider = default_params(dtype)
    if slider.platform.mass_kg.ndim == 0:
        slider = agent_slider_params(slider, n_agents)
    check_agent_axis(slider, n_agents)
    parts = {"table": default_table(dtype), "sensing": default_sensing(dtype), "disturbance": default_disturbance(dtype)}
    top = {"contact_restitution": jnp.asarray(0.5, dtype)}
    top_fields = {f.name for f in dataclasses.fields(WorldParams)} - {"slider", *parts}
    sub_changes: dict[str, dict] = {k: {} for k in parts}
    for name, value in overrides.items():
        if name in top_fields:
            top[name] = jnp.asarray(value, dtype) if name == "contact_restitution" else value
            continue
        for part, cls in _SUB.items():
            if name in {f.name for f in dataclasses.fields(cls)}:
                sub_changes[part][name] = jnp.asarray(value, dtype)
                break
        else:
            raise ValueError(f"unknown world parameter {name!r}")
    parts = {k: v.replace(**sub_changes[k]) for k, v in parts.items()}
    return WorldParams(slider=slider, n_agents=n_agents, **parts, **top)


def check_agent_axis(slider: SliderParams, n_agents: int) -> None:
    """Raise ``ValueError`` unless every leaf of ``slider`` leads with ``n_agents``."""
    bad = [
        jax.tree_util.keystr(path)
        for path, leaf in jax.tree_util.tree_leaves_with_path(slider)
        if np.ndim(leaf) == 0 or np.shape(leaf)[0] != n_agents
    ]
    if bad:
        raise ValueError(f"SliderParams leaves must have leading agent axis {n_agents}; these do not: {bad}")
