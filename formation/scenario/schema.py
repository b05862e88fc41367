"""The validated, frozen form of a scenario file (``docs/scenarios.md``).

Every object here is a frozen, hashable dataclass of Python values (numbers,
strings, tuples, :mod:`formation.scenario.dist` distributions): a
:class:`Scenario` is *static configuration* and can key a ``jit`` cache.
Arrays are made from it only by :func:`formation.scenario.sample`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from formation.params import CALIBRATED_BEARING_FLOW_KG_S, DEFAULT_EXHAUST_VELOCITY_M_S, PAPER_N_THRUSTERS
from formation.scenario.dist import Dist, Fixed
from formation.world.params import DEFAULT_SENSING as _S

#: Thrusters per slider in the paper's layout (numbered 1..8 in files).
N_THRUSTERS = PAPER_N_THRUSTERS


@dataclasses.dataclass(frozen=True)
class TableSpec:
    """The table (``[table]``).

    Attributes:
        size_m: ``(x, y)`` extent, m.
        edge: ``"bumper"`` or ``"drop"``.
        restitution: bumper coefficient of restitution.
        tilt_mrad: tilt angle from the horizontal, mrad (dispersible).
        tilt_azimuth_deg: downhill direction from X, deg (dispersible).
        contact_restitution: slider-slider coefficient of restitution.
    """

    size_m: tuple[float, float] = (4.0, 4.0)
    edge: str = "bumper"
    restitution: float = 0.5
    tilt_mrad: Dist = Fixed(0.0)
    tilt_azimuth_deg: Dist = Fixed(0.0)
    contact_restitution: float = 0.5


@dataclasses.dataclass(frozen=True)
class SensingSpec:
    """The sensors (``[sensing]``); angles in degrees, see ``docs/scenarios.md``.
    Defaults: :data:`formation.world.params.DEFAULT_SENSING` (in radians there)."""

    range_m: float = _S["range_m"]
    fov_deg: float = math.degrees(_S["fov_rad"])
    slots: int | None = None  # None: A - 1 (every neighbour can be seen)
    # The noise fields are dispersible (docs/scenarios.md): a Dist each.
    neighbour_position_std_m: Dist = Fixed(_S["neighbour_position_std_m"])
    neighbour_heading_std_deg: Dist = Fixed(math.degrees(_S["neighbour_heading_std_rad"]))
    neighbour_velocity_std_m_s: Dist = Fixed(_S["neighbour_velocity_std_m_s"])
    dropout: Dist = Fixed(_S["dropout_prob"])
    position_std_m: Dist = Fixed(_S["position_std_m"])
    heading_std_deg: Dist = Fixed(math.degrees(_S["heading_std_rad"]))
    velocity_std_m_s: Dist = Fixed(_S["velocity_std_m_s"])
    yaw_rate_std_deg_s: Dist = Fixed(math.degrees(_S["yaw_rate_std_rad_s"]))
    pressure_std_bar: Dist = Fixed(_S["pressure_std_bar"])


#: The dispersible fields of ``[sensing]`` (all but the geometry and the slot count).
SENSING_NOISE_FIELDS = (
    "neighbour_position_std_m",
    "neighbour_heading_std_deg",
    "neighbour_velocity_std_m_s",
    "dropout",
    "position_std_m",
    "heading_std_deg",
    "velocity_std_m_s",
    "yaw_rate_std_deg_s",
    "pressure_std_bar",
)


@dataclasses.dataclass(frozen=True)
class DisturbanceSpec:
    """Actuation noise (``[disturbance]``).

    Attributes:
        thrust_noise_std: relative std of each thruster's magnitude per firing (dispersible).
        command_delay_s: delay between command and valves, s (whole substeps).
    """

    thrust_noise_std: Dist = Fixed(0.05)
    command_delay_s: float = 0.0


@dataclasses.dataclass(frozen=True)
class AirSpec:
    """The air model's options for every slider (``[air]``).

    Attributes:
        thermal: the thermal tank and regulator model
            (:attr:`formation.params.AirParams.thermal`; default: isothermal).
    """

    thermal: bool = False


@dataclasses.dataclass(frozen=True)
class ControllerSpec:
    """A controller: a policy name from :data:`policies.POLICIES` and its gains.

    Attributes:
        policy: registry name.
        gains: ``((name, value), ...)`` sorted, every gain of the policy (its
            defaults filled in); values are floats, ints, strings or tuples.
    """

    policy: str
    gains: tuple[tuple[str, Any], ...] = ()

    def gain_dict(self) -> dict[str, Any]:
        return dict(self.gains)


@dataclasses.dataclass(frozen=True)
class FaultSpec:
    """A Bernoulli thruster fault of one agent (``[[agents.faults]]``).

    Attributes:
        happens: :class:`~formation.scenario.dist.Bernoulli` of the file's
            ``probability`` (1: the fault happens in every run).
        thruster: the failing thruster's number 1..8 (a ``Fixed`` or a
            ``Choice`` of thruster numbers; default: any of the eight).
        stuck_open: 1 stuck open, 0 stuck closed (``Fixed``), or
            ``Bernoulli(0.5)`` for ``stuck = "random"``.
        start_s: onset, s of simulated time from the run's start (dispersible).
    """

    happens: Dist
    thruster: Dist
    stuck_open: Dist
    start_s: Dist = Fixed(0.0)


@dataclasses.dataclass(frozen=True)
class AgentSpec:
    """One slider (``[[agents]]``).

    Attributes:
        name: unique identifier.
        position_m: ``(x, y)`` initial centre, m, inertial (dispersible).
        heading_deg: initial heading, deg (dispersible).
        velocity_m_s: ``(v_x, v_y)`` initial velocity in the *inertial* frame, m/s.
        yaw_rate_deg_s: initial yaw rate, deg/s.
        pressure_bar: initial tank pressure (the air budget), bar absolute
            (from ambient to the rating).
        bearing_flow_kg_s, exhaust_velocity_m_s: the air model's bearing
            flow and nozzle exhaust velocity (dispersible; ``formation fit``
            writes them; defaults :mod:`formation.params`).
        mass_kg, inertia_kg_m2: rigid body (dispersible).
        thrust_scale: ``(8,)`` actual/nominal thrust per thruster.
        misalignment_deg: ``(8,)`` nozzle misalignment per thruster, deg.
        com_offset_mm: ``(x, y)`` centre of mass from the geometric centre,
            body frame, mm (dispersible; ``formation fit`` writes it).
        stuck_closed, stuck_open: thruster numbers 1..8 with valve faults
            (from t = 0, in every run).
        faults: Bernoulli faults (:class:`FaultSpec`), each drawn per run.
        controller: default controller (phases may override it).
    """

    name: str
    position_m: tuple[Dist, Dist]
    heading_deg: Dist = Fixed(0.0)
    velocity_m_s: tuple[Dist, Dist] = (Fixed(0.0), Fixed(0.0))
    yaw_rate_deg_s: Dist = Fixed(0.0)
    pressure_bar: Dist = Fixed(200.0)
    bearing_flow_kg_s: Dist = Fixed(CALIBRATED_BEARING_FLOW_KG_S)
    exhaust_velocity_m_s: Dist = Fixed(DEFAULT_EXHAUST_VELOCITY_M_S)
    mass_kg: Dist = Fixed(4.436)
    inertia_kg_m2: Dist = Fixed(1.092)
    thrust_scale: tuple[Dist, ...] = (Fixed(1.0),) * N_THRUSTERS
    misalignment_deg: tuple[Dist, ...] = (Fixed(0.0),) * N_THRUSTERS
    com_offset_mm: tuple[Dist, Dist] = (Fixed(0.0), Fixed(0.0))
    stuck_closed: tuple[int, ...] = ()
    stuck_open: tuple[int, ...] = ()
    faults: tuple[FaultSpec, ...] = ()
    controller: ControllerSpec = ControllerSpec("idle")


@dataclasses.dataclass(frozen=True)
class PhaseSpec:
    """One phase of the timeline (``[[phases]]``).

    Attributes:
        name: label (default ``"<task><index>"``).
        task: registry name in :data:`formation.tasks.TASKS`.
        timeout_s: the phase fails if not successful this long after it starts.
        agents: participant indices (default: all agents).
        criteria: the task's validated spec (a frozen object of the task).
        controllers: ``(A,)`` controller of every agent during this phase (the
            agent's default unless ``[phases.controllers]`` overrides it).
        advance: ``"on_success"`` (the phase ends when its task succeeds) or
            ``"at_timeout"`` (it lasts ``timeout_s`` and then goes on if its
            task succeeded at some step; :mod:`formation.tasks.timeline`).
    """

    name: str
    task: str
    timeout_s: float
    agents: tuple[int, ...]
    criteria: Any
    controllers: tuple[ControllerSpec, ...]
    advance: str = "on_success"


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A whole validated scenario.

    Attributes:
        name: versioned name, e.g. ``docking_v1``.
        source: the file it came from (for messages), or ``"<string>"``.
        description: free text.
        duration_s: total simulated time of a run, s.
        control_dt_s: control step, s (the paper's 0.5 s).
        table, sensing, disturbance: the world.
        agents: the sliders.
        phases: the timeline.
        air: the air model's options (``[air]``).
    """

    name: str
    source: str
    description: str
    duration_s: float
    control_dt_s: float
    table: TableSpec
    sensing: SensingSpec
    disturbance: DisturbanceSpec
    agents: tuple[AgentSpec, ...]
    phases: tuple[PhaseSpec, ...]
    air: AirSpec = AirSpec()

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    @property
    def n_steps(self) -> int:
        """Control steps of a run."""
        return int(round(self.duration_s / self.control_dt_s))

    @property
    def agent_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.agents)
