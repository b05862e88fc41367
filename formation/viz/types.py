"""Plain NumPy containers that the recorder draws: what the table looks like
(:class:`VizMeta`), what happened on it (:class:`VizTrajectory`), and the
discrete things worth a line in the log (:class:`Event`).

Nothing here is traced or jitted: the recorder runs after the simulation, on
arrays already pulled to the host. Adapters from the simulator's own objects
(scenario, rollout trajectory) live in :mod:`formation.viz.adapters`.

Shapes: ``T`` time points, ``A`` agents, ``N`` thrusters per agent, ``K``
control steps with a valve pattern (``K <= T``), ``S`` substeps per control step.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np

from formation.params import (
    PAPER_DIAMETER_M,
    PAPER_NOZZLE_ANGLES_DEG,
    PAPER_THRUSTER_POSITIONS_MM,
    Timing,
)

#: Levels the viewer's text-log view knows (``rr.TextLogLevel``).
LEVELS = ("TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL")


@dataclasses.dataclass(frozen=True)
class PhaseGeometry:
    """Task geometry shown while one phase of a scenario is active.

    Positions are in the table frame (m); angles in rad from the table's X axis.

    Attributes:
        name: phase name, shown in the event log at the phase change.
        ports: ``(P, 3)`` docking ports ``[x, y, approach_angle]``; the arrow
            points the way a docking slider must travel to dock.
        slots: ``(Q, 2)`` formation slots.
        zones: ``(Z, 3)`` rendezvous zones ``[x, y, radius]``.
        port_labels, slot_labels, zone_labels: one label per item (or empty).
    """

    name: str = ""
    ports: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    slots: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    zones: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    port_labels: tuple[str, ...] = ()
    slot_labels: tuple[str, ...] = ()
    zone_labels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name, width in (("ports", 3), ("slots", 2), ("zones", 3)):
            value = np.asarray(getattr(self, name), np.float64)
            value = value.reshape(-1, width) if value.size else np.zeros((0, width))
            object.__setattr__(self, name, value)
            labels = getattr(self, f"{name[:-1]}_labels")
            if labels and len(labels) != len(value):
                raise ValueError(f"PhaseGeometry.{name[:-1]}_labels has {len(labels)} labels for {len(value)} {name}")
            object.__setattr__(self, f"{name[:-1]}_labels", tuple(labels))


@dataclasses.dataclass(frozen=True)
class VizMeta:
    """Static description of what is drawn: agents, table, slider geometry.

    Attributes:
        agent_names: ``A`` names; each becomes an entity ``table/sliders/<name>``.
        table_size_m: ``(width, height)``; the table is ``[0, w] x [0, h]``.
        radius_m: disc radius, scalar or ``(A,)``.
        thruster_position_m: ``(N, 2)`` nozzle positions in the body frame.
        nozzle_angle_rad: ``(N,)`` exhaust directions in the body frame (the
            force is opposite; DESIGN erratum 2). Arrows point along the exhaust.
        control_dt_s: one control step (valve patterns are ``S`` substeps of it).
        substep_dt_s: one substep.
        phases: task geometry per phase index (empty: no task geometry).
        sensing_range_m, sensing_fov_rad: used to draw sensing links from the
            geometry when a trajectory carries no measured link mask. ``None``
            range: no geometric links.
        metric_units: optional ``{metric name: unit}`` used in plot titles.
        title: shown as the application / tab name.
    """

    agent_names: tuple[str, ...]
    table_size_m: tuple[float, float] = (4.0, 4.0)
    radius_m: float | np.ndarray = PAPER_DIAMETER_M / 2
    thruster_position_m: np.ndarray = dataclasses.field(
        default_factory=lambda: np.asarray(PAPER_THRUSTER_POSITIONS_MM) / 1000.0
    )
    nozzle_angle_rad: np.ndarray = dataclasses.field(default_factory=lambda: np.deg2rad(PAPER_NOZZLE_ANGLES_DEG))
    control_dt_s: float = Timing().control_dt_s
    substep_dt_s: float = Timing().substep_dt_s
    phases: tuple[PhaseGeometry, ...] = ()
    sensing_range_m: float | None = None
    sensing_fov_rad: float = 2 * np.pi
    metric_units: Mapping[str, str] = dataclasses.field(default_factory=dict)
    title: str = "formation"

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.agent_names)
        if not names:
            raise ValueError("VizMeta.agent_names is empty")
        if len(set(names)) != len(names):
            raise ValueError(f"VizMeta.agent_names has duplicates: {names}")
        for n in names:
            if not n or "/" in n or " " in n:
                raise ValueError(f"VizMeta.agent_names: {n!r} is not usable as an entity path part")
        object.__setattr__(self, "agent_names", names)
        pos = np.asarray(self.thruster_position_m, np.float64)
        ang = np.asarray(self.nozzle_angle_rad, np.float64)
        if pos.ndim != 2 or pos.shape[1] != 2 or ang.shape != (pos.shape[0],):
            raise ValueError(f"VizMeta thruster layout: position {pos.shape} and angle {ang.shape} do not match (N, 2) / (N,)")
        object.__setattr__(self, "thruster_position_m", pos)
        object.__setattr__(self, "nozzle_angle_rad", ang)
        radius = np.broadcast_to(np.asarray(self.radius_m, np.float64), (len(names),)).copy()
        object.__setattr__(self, "radius_m", radius)
        object.__setattr__(self, "table_size_m", (float(self.table_size_m[0]), float(self.table_size_m[1])))
        object.__setattr__(self, "phases", tuple(self.phases))

    @property
    def n_agents(self) -> int:
        return len(self.agent_names)

    @property
    def n_thrusters(self) -> int:
        return self.thruster_position_m.shape[0]


@dataclasses.dataclass(frozen=True)
class Event:
    """One discrete happening, logged as a ``TextLog`` line at ``time_s``.

    Attributes:
        time_s: simulated time, s.
        kind: ``collision``, ``edge``, ``grounded``, ``lost``, ``phase``,
            ``success``, ``failure``, or anything else.
        text: the line shown.
        level: one of :data:`LEVELS`.
        position_m: optional ``(x, y)`` on the table, m, where it happened (a
            contact point, a latch); drawn as a labelled marker.
        label: the marker's label (e.g. the impact speed).
    """

    time_s: float
    kind: str
    text: str
    level: str = "INFO"
    position_m: tuple[float, float] | None = None
    label: str = ""

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"Event.level must be one of {LEVELS}, got {self.level!r}")


@dataclasses.dataclass(frozen=True)
class VizTrajectory:
    """One simulated run as host arrays.

    Attributes:
        time_s: ``(T,)`` times of the states, s (increasing).
        states: ``(T, A, 6)`` ``[x, y, theta, v_x, v_y, r]``, body-frame velocities.
        valve_open: ``(K, S, A, N)`` bool, the valve pattern of control step
            ``k``, which starts at ``time_s[k]``; ``None``: no thruster drawing.
        valve_fraction: ``(K, A, N)`` fraction of step ``k`` each valve was
            open (``StepEvents.valve_open_fraction``); used when ``valve_open``
            is ``None`` (enough for ``thrusters="control"``).
        pressure_bar: ``(T, A)`` tank pressure, or ``None``.
        air_used_kg: ``(T, A)`` air drawn from the tank since the start, or ``None``.
        phase: ``(T,)`` int, task phase index into ``VizMeta.phases``, or ``None``.
        sensed: ``(T, A, A)`` bool, ``sensed[t, i, j]``: agent ``i`` measures
            ``j``; ``None``: derive from ``VizMeta.sensing_range_m`` if set.
        lost: ``(T, A)`` bool, the slider has left the table (drop edges); it
            is no longer drawn.
        metrics: ``{name: (T,) or (T, A)}`` extra time series (formation error,
            distance to dock, ...).
        events: discrete events, any order.
        ports, slots, zones: optional time-varying task geometry ``(T, P, 3)``,
            ``(T, Q, 2)``, ``(T, Z, 3)`` (e.g. a port on a moving target), NaN
            rows where absent; when given they replace the phase geometry of
            :class:`VizMeta` (``formation.viz.task_geometry`` makes them).
        task_labels: ``{"ports"|"slots"|"zones": labels}``, one per column of
            the time-varying geometry.
    """

    time_s: np.ndarray
    states: np.ndarray
    valve_open: np.ndarray | None = None
    valve_fraction: np.ndarray | None = None
    pressure_bar: np.ndarray | None = None
    air_used_kg: np.ndarray | None = None
    phase: np.ndarray | None = None
    sensed: np.ndarray | None = None
    lost: np.ndarray | None = None
    metrics: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    events: Sequence[Event] = ()
    ports: np.ndarray | None = None
    slots: np.ndarray | None = None
    zones: np.ndarray | None = None
    task_labels: Mapping[str, Sequence[str]] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.asarray(self.time_s, np.float64).reshape(-1)
        s = np.asarray(self.states, np.float64)
        if s.ndim != 3 or s.shape[0] != t.shape[0] or s.shape[2] != 6:
            raise ValueError(f"VizTrajectory.states must be (T, A, 6) with T = len(time_s) = {t.shape[0]}, got {s.shape}")
        if t.size > 1 and np.any(np.diff(t) <= 0):
            raise ValueError("VizTrajectory.time_s must be strictly increasing")
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "states", s)
        T, A = s.shape[:2]
        if self.valve_open is not None:
            v = np.asarray(self.valve_open).astype(bool)
            if v.ndim != 4 or v.shape[0] > T or v.shape[2] != A:
                raise ValueError(f"VizTrajectory.valve_open must be (K <= {T}, S, {A}, N), got {v.shape}")
            object.__setattr__(self, "valve_open", v)
        if self.valve_fraction is not None:
            f = np.asarray(self.valve_fraction, np.float64)
            if f.ndim != 3 or f.shape[0] > T or f.shape[1] != A:
                raise ValueError(f"VizTrajectory.valve_fraction must be (K <= {T}, {A}, N), got {f.shape}")
            object.__setattr__(self, "valve_fraction", f)
        for name, dtype in (("pressure_bar", np.float64), ("air_used_kg", np.float64), ("lost", bool)):
            value = getattr(self, name)
            if value is not None:
                value = np.asarray(value).astype(dtype)
                if value.shape != (T, A):
                    raise ValueError(f"VizTrajectory.{name} must be ({T}, {A}), got {value.shape}")
                object.__setattr__(self, name, value)
        if self.phase is not None:
            p = np.asarray(self.phase).astype(np.int64).reshape(-1)
            if p.shape != (T,):
                raise ValueError(f"VizTrajectory.phase must be ({T},), got {p.shape}")
            object.__setattr__(self, "phase", p)
        if self.sensed is not None:
            m = np.asarray(self.sensed).astype(bool)
            if m.shape != (T, A, A):
                raise ValueError(f"VizTrajectory.sensed must be ({T}, {A}, {A}), got {m.shape}")
            object.__setattr__(self, "sensed", m)
        metrics = {}
        for name, value in dict(self.metrics).items():
            value = np.asarray(value, np.float64)
            if value.shape not in ((T,), (T, A)):
                raise ValueError(f"VizTrajectory.metrics[{name!r}] must be ({T},) or ({T}, {A}), got {value.shape}")
            metrics[str(name)] = value
        object.__setattr__(self, "metrics", metrics)
        for name, width in (("ports", 3), ("slots", 2), ("zones", 3)):
            value = getattr(self, name)
            if value is not None:
                value = np.asarray(value, np.float64)
                if value.ndim != 3 or value.shape[0] != T or value.shape[2] != width:
                    raise ValueError(f"VizTrajectory.{name} must be ({T}, M, {width}), got {value.shape}")
                object.__setattr__(self, name, value)
        object.__setattr__(self, "events", tuple(sorted(self.events, key=lambda e: e.time_s)))

    @property
    def n_times(self) -> int:
        return self.states.shape[0]

    @property
    def n_agents(self) -> int:
        return self.states.shape[1]
