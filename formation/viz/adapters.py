"""From the simulator's objects to the recorder's NumPy containers.

* :func:`meta_from_world` / :func:`meta_from_scenario`: a :class:`VizMeta`.
* :func:`events_from_steps`: ``StepEvents`` stacked over steps -> :class:`Event` s.
* :func:`trajectory_from_steps`: a Python loop of ``formation.world.step``
  calls (initial state + what each step returned) -> :class:`VizTrajectory`.

Everything converts with ``np.asarray`` first: call these on results, never
inside traced code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from formation import air as air_model
from formation.params import PAPER_DIAMETER_M, default_air
from formation.rollout import failure_name
from formation.tasks import FAILED, SUCCEEDED
from formation.viz.task_geometry import task_geometry
from formation.viz.types import Event, PhaseGeometry, VizMeta, VizTrajectory


#: Slack when comparing a step's end time with the run's end time, s (float32
#: times of a 0.5 s step; far below a step).
END_TOL_S = 1e-4


def _np(x):
    return None if x is None else np.asarray(x)


def meta_from_world(params, agent_names: Sequence[str] | None = None, **overrides) -> VizMeta:
    """A :class:`VizMeta` from ``formation.world.WorldParams``.

    Args:
        params: the environment (one, not batched over environments).
        agent_names: names (default ``s0, s1, ...``).
        **overrides: any other :class:`VizMeta` field (``phases``, ``title``, ...).
    """
    sp = params.slider
    a = params.n_agents
    fov = float(np.asarray(params.sensing.fov_rad))
    fields = dict(
        agent_names=tuple(agent_names) if agent_names is not None else tuple(f"s{i}" for i in range(a)),
        table_size_m=tuple(float(v) for v in np.asarray(params.table.size_m)),
        radius_m=np.asarray(sp.platform.radius_m, np.float64).reshape(a),
        # The nominal layout of agent 0 (the paper's, unless a scenario changes it).
        thruster_position_m=np.asarray(sp.thrusters.position_m, np.float64)[0],
        nozzle_angle_rad=np.asarray(sp.thrusters.nozzle_angle_rad, np.float64)[0],
        control_dt_s=sp.timing.control_dt_s,
        substep_dt_s=sp.timing.substep_dt_s,
        sensing_range_m=float(np.asarray(params.sensing.range_m)),
        sensing_fov_rad=min(fov, 2 * math.pi),
    )
    fields.update(overrides)
    return VizMeta(**fields)


def meta_from_scenario(scenario, **overrides) -> VizMeta:
    """A :class:`VizMeta` from a ``formation.scenario.Scenario`` (names, table,
    control step, sensing; phases by name, their geometry comes per time from
    :func:`formation.viz.task_geometry.task_geometry`)."""
    fields = dict(
        agent_names=scenario.agent_names,
        table_size_m=tuple(scenario.table.size_m),
        radius_m=PAPER_DIAMETER_M / 2,
        control_dt_s=scenario.control_dt_s,
        phases=tuple(PhaseGeometry(name=p.name) for p in scenario.phases),
        sensing_range_m=scenario.sensing.range_m,
        sensing_fov_rad=min(math.radians(scenario.sensing.fov_deg), 2 * math.pi),
        title=scenario.name,
    )
    fields.update(overrides)
    return VizMeta(**fields)


def _rising(flags: np.ndarray) -> np.ndarray:
    """True where a flag turns on (first step included)."""
    prev = np.concatenate([np.zeros_like(flags[:1]), flags[:-1]])
    return flags & ~prev


def events_from_steps(
    step_end_s: np.ndarray,
    agent_names: Sequence[str],
    *,
    collided_with: np.ndarray | None = None,
    edge_hit: np.ndarray | None = None,
    newly_grounded: np.ndarray | None = None,
    newly_lost: np.ndarray | None = None,
    states: np.ndarray | None = None,
    contact_events: np.ndarray | None = None,
    impact_speed_m_s: np.ndarray | None = None,
    states_after: np.ndarray | None = None,
    radius_m: float = PAPER_DIAMETER_M / 2,
    latch_root: np.ndarray | None = None,
) -> list[Event]:
    """Discrete events of ``K`` control steps.

    Each event is stamped with the end time of the step it happened in (the
    time of the first state that shows it). A contact lasting several steps is
    one event (when the pair first touches), likewise an edge hit.

    Args:
        step_end_s: ``(K,)`` end time of each step, s.
        agent_names: ``A`` names.
        collided_with: ``(K, A, A)`` bool, symmetric.
        edge_hit, newly_grounded, newly_lost: ``(K, A)`` bool.
        states: ``(K, A, 6)`` states at the start of each step; when given, a
            collision line reports the closing speed of the pair.
        contact_events: ``(K, A, A)`` int, the world's contact events (touches
            begun) per step; when given they are the ``contact`` events (one
            per touch, with ``impact_speed_m_s`` ``(K, A, A)`` in the text and
            label) instead of the rising edges of ``collided_with``.
        states_after: ``(K, A, 6)`` states at the end of each step: places a
            contact event's marker on the line of centres, at the first
            agent's rim (``radius_m``).
        latch_root: ``(K, A)`` int, the world's docking latches after each
            step: a ``latch`` event (and marker, between the two centres) when
            an agent is welded to another (labelled with the capture's impact
            speed where it touched).

    Returns:
        Events, time-ordered.
    """
    out: list[Event] = []
    names = list(agent_names)
    t = np.asarray(step_end_s, np.float64)
    if latch_root is not None:
        lr = np.asarray(latch_root)
        before = np.concatenate([np.full_like(lr[:1], -1), lr[:-1]])
        for k, i in zip(*np.nonzero((lr >= 0) & (lr != before))):
            j = int(lr[k, i])
            where = None
            if states_after is not None:
                s = np.asarray(states_after, np.float64)[k]
                where = tuple(float(v) for v in 0.5 * (s[i, :2] + s[j, :2]))
            speed = 0.0 if impact_speed_m_s is None else float(np.asarray(impact_speed_m_s)[k, i, j])
            label = f"latched at {speed:.3f} m/s" if speed > 0 else "latched"  # the capture's impact, if it touched
            out.append(Event(float(t[k]), "latch", f"{names[i]} {label} to {names[j]}: one rigid body", "INFO", where, label))
    if contact_events is not None:
        ce = np.asarray(contact_events)
        speed = np.zeros(ce.shape) if impact_speed_m_s is None else np.asarray(impact_speed_m_s, np.float64)
        for k, i, j in zip(*np.nonzero(ce > 0)):
            if i >= j:
                continue
            label = f"{speed[k, i, j]:.3f} m/s"
            where = None
            if states_after is not None:
                s = np.asarray(states_after, np.float64)[k]
                d = s[j, :2] - s[i, :2]
                where = tuple(float(v) for v in s[i, :2] + radius_m * d / max(np.hypot(*d), 1e-12))
            out.append(Event(float(t[k]), "contact", f"{names[i]} - {names[j]} touch at {label}", "WARN", where, label))
    elif collided_with is not None:
        c = np.asarray(collided_with, bool)
        for k, i, j in zip(*np.nonzero(_rising(c))):
            if i >= j:
                continue
            text = f"{names[i]} - {names[j]}"
            if states is not None:
                s = np.asarray(states, np.float64)[k]
                closing = _closing_speed(s[i], s[j])
                text += f", closing at {closing:.3f} m/s"
            out.append(Event(float(t[k]), "collision", text, "WARN"))
    for flags, kind, level, what in (
        (edge_hit, "edge", "WARN", "hit a table edge"),
        (newly_grounded, "grounded", "ERROR", "grounded (tank below the bearing set point)"),
        (newly_lost, "lost", "ERROR", "fell off the table"),
    ):
        if flags is None:
            continue
        f = np.asarray(flags, bool)
        f = _rising(f) if kind == "edge" else f
        for k, i in zip(*np.nonzero(f)):
            out.append(Event(float(t[k]), kind, f"{names[i]} {what}", level))
    return sorted(out, key=lambda e: e.time_s)


def _inertial_velocity(s: np.ndarray) -> np.ndarray:
    c, sn = np.cos(s[2]), np.sin(s[2])
    return np.array([c * s[3] - sn * s[4], sn * s[3] + c * s[4]])


def _closing_speed(si: np.ndarray, sj: np.ndarray) -> float:
    """Speed at which ``j`` approaches ``i`` along the line of centres, m/s."""
    d = sj[:2] - si[:2]
    n = d / max(np.hypot(*d), 1e-12)
    return float(-np.dot(_inertial_velocity(sj) - _inertial_velocity(si), n))


def trajectory_from_steps(
    initial_state,
    steps: Sequence[tuple],
    params,
    *,
    agent_names: Sequence[str] | None = None,
    extra_events: Sequence[Event] = (),
) -> VizTrajectory:
    """Stack a Python loop over ``formation.world.step`` into a trajectory.

    Args:
        initial_state: the ``WorldState`` before the first step.
        steps: ``[(state_after, step_events), ...]``.
        params: the ``WorldParams`` (for the air model and the names' count).
        agent_names: names for the event text.
        extra_events: appended as they are.

    Returns:
        A :class:`VizTrajectory` with ``K + 1`` states; the valve pattern per
        substep if the world traced substeps, else the per-step duty.
    """
    states_ws = [initial_state] + [s for s, _ in steps]
    events = [e for _, e in steps]
    time_s = np.asarray([float(np.asarray(w.time_s)) for w in states_ws])
    states = np.stack([np.asarray(w.sliders.state, np.float64) for w in states_ws])
    pressure = np.stack([np.asarray(air_model.tank_pressure_bar(w.sliders.air, params.slider.air)) for w in states_ws])
    used = np.stack([np.asarray(w.air_used_kg, np.float64) for w in states_ws])
    lost = np.stack([np.asarray(w.lost, bool) for w in states_ws])
    names = agent_names or [f"s{i}" for i in range(states.shape[1])]
    valve_open = valve_fraction = None
    if events and all(e.trace is not None for e in events):
        valve_open = np.stack([np.asarray(e.trace.valve_open, bool) for e in events])
    elif events:
        valve_fraction = np.stack([np.asarray(e.valve_open_fraction, np.float64) for e in events])
    stacked = {
        name: np.stack([np.asarray(getattr(e, name)) for e in events]) if events else None
        for name in ("collided_with", "edge_hit", "newly_grounded", "newly_lost")
    }
    if events:
        stacked["contact_events"] = np.stack([np.asarray(e.pair_contact_events) for e in events])
        stacked["impact_speed_m_s"] = np.stack([np.asarray(e.impact_speed_m_s) for e in events])
        stacked["latch_root"] = np.stack([np.asarray(w.latch_root) for w in states_ws[1:]])
    radius = float(np.asarray(params.slider.platform.radius_m).reshape(-1)[0])
    items = (
        events_from_steps(time_s[1:], names, states=states[:-1], states_after=states[1:], radius_m=radius, **stacked)
        if events
        else []
    )
    return VizTrajectory(
        time_s=time_s,
        states=states,
        valve_open=valve_open,
        valve_fraction=valve_fraction,
        pressure_bar=pressure,
        air_used_kg=used,
        lost=lost,
        events=[*items, *extra_events],
    )


def _entity_name(text: str) -> str:
    """A phase or metric name usable as one entity path part."""
    out = "".join(ch if ch.isalnum() or ch in "_-." else "_" for ch in str(text))
    return out or "_"


def _air_used_kg(pressure_bar: np.ndarray) -> np.ndarray:
    """Air drawn since the start, from the tank pressure (the tank only empties),
    with the default air model in float64."""
    import jax

    air = jax.tree.map(lambda x: np.asarray(x, np.float64), default_air())
    mass = np.asarray(air_model.mass_from_pressure(np.asarray(pressure_bar, np.float64), air))
    return mass[:1] - mass


def trajectory_from_rollout(outputs: dict, scenario, run: int | None = None) -> VizTrajectory:
    """One run of ``formation.rollout.run_batch(..., record=True)`` as a trajectory.

    The recorded steps up to the run's end (``end_time_s``; a recorded rollout
    flies on to the scenario's duration) become ``K + 1`` time points
    (``traj/initial_state`` at ``t = 0``), so the recording ends with the run
    and its air used is the results file's. Valves are drawn from ``traj/valve_open_fraction`` (the
    rollout keeps no per-substep pattern); sensing links from the scenario's
    range and field of view (geometry, no dropout: the rollout records no
    detections); air used from the tank pressure; task geometry, metrics and
    the phase / outcome events from the scenario and the outputs.

    Args:
        outputs: the dict of ``run_batch`` (leading run axis) or ``run_one``.
        scenario: the ``Scenario`` flown.
        run: index along the run axis (``None`` for ``run_one`` outputs).

    Raises:
        ValueError: the outputs were made without ``record=True``.
    """
    if "traj/state" not in outputs:
        raise ValueError("rollout outputs hold no trajectory: run them with record=True")
    o = {k: (np.asarray(v)[run] if run is not None else np.asarray(v)) for k, v in outputs.items()}
    # A recorded rollout flies the whole duration (controllers silent once the
    # run has ended); the recording ends with the run, so that what it shows
    # (air used, edge hits) is what the results file says.
    end_time = float(o["end_time_s"])
    n_keep = max(1, int(np.searchsorted(o["traj/time_s"].astype(np.float64), end_time + END_TOL_S, side="right")))
    o = {k: (v[:n_keep] if k.startswith("traj/") and k != "traj/initial_state" else v) for k, v in o.items()}
    names = scenario.agent_names
    n_phases = len(scenario.phases)
    step_end = o["traj/time_s"].astype(np.float64)
    time_s = np.concatenate([[0.0], step_end])
    states = np.concatenate([o["traj/initial_state"][None], o["traj/state"]]).astype(np.float64)
    pressure = np.concatenate([o["initial_pressure_bar"][None], o["traj/pressure_bar"]]).astype(np.float64)
    lost = np.concatenate([np.zeros((1, len(names)), bool), o["traj/lost"]])
    last_phase = n_phases if bool(o["traj/done"][-1]) else int(o["traj/phase"][-1])
    phase = np.concatenate([o["traj/phase"], [last_phase]]).astype(np.int64)

    events = events_from_steps(
        step_end,
        names,
        collided_with=o["traj/collided_with"],
        edge_hit=o["traj/edge_hit"],
        newly_grounded=_rising(o["traj/grounded"]),
        newly_lost=_rising(o["traj/lost"]),
        states=states[:-1],
        contact_events=o.get("traj/pair_contact_events"),
        impact_speed_m_s=o.get("traj/impact_speed_m_s"),
        states_after=states[1:],
        latch_root=o.get("traj/latch_root"),
    )
    for p, spec in enumerate(scenario.phases):
        start, end = float(o["phase_start_s"][p]), float(o["phase_end_s"][p])
        if math.isfinite(start):
            events.append(Event(start, "phase", f"{spec.name} ({spec.task}) begins"))
        status = int(o["phase_status"][p])
        if math.isfinite(end) and status == SUCCEEDED:
            events.append(Event(end, "phase", f"{spec.name} succeeded after {float(o['phase_time_s'][p]):.1f} s"))
        elif math.isfinite(end) and status == FAILED:
            events.append(Event(end, "phase", f"{spec.name} failed: {failure_name(o['phase_failure'][p])}", "ERROR"))
    events = [e for e in events if e.time_s <= end_time + END_TOL_S]
    if bool(o["success"]):
        events.append(Event(end_time, "success", "every phase succeeded"))
    else:
        events.append(Event(end_time, "failure", "the run failed", "ERROR"))

    metrics = {}
    for key, value in o.items():
        if key.startswith("traj/metric/"):
            _, _, index, metric = key.split("/", 3)
            label = f"{_entity_name(scenario.phases[int(index)].name)}.{_entity_name(metric)}"
            metrics[label] = np.concatenate([[np.nan], value.astype(np.float64)])

    ports, slots, zones, labels = task_geometry(
        scenario.phases, time_s, states, phase, np.full(len(names), PAPER_DIAMETER_M / 2), names
    )
    return VizTrajectory(
        time_s=time_s,
        states=states,
        valve_fraction=o["traj/valve_open_fraction"],
        pressure_bar=pressure,
        air_used_kg=_air_used_kg(pressure),
        phase=phase,
        lost=lost,
        metrics=metrics,
        events=events,
        ports=ports,
        slots=slots,
        zones=zones,
        task_labels=labels,
    )
