"""What to draw, as columns: each function turns trajectory arrays into
:class:`Batch` es (one entity, one archetype, flat instance arrays, instances
per row, the row times). :mod:`formation.viz.recorder` sends a batch with
one ``rr.send_columns``; :class:`formation.viz.LiveLogger` logs a one-row batch
with ``rr.log``. No rerun calls here except naming archetypes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import rerun as rr

from formation.viz import geometry as geo
from formation.viz.entities import (
    CONTACT_COLOR,
    LATCH_COLOR,
    LINK_COLOR,
    LINK_ONE_WAY_COLOR,
    PORT_COLOR,
    SLOT_COLOR,
    ZONE_COLOR,
    Paths,
    agent_colors,
)
from formation.viz.types import Event, VizMeta

#: Length of an exhaust arrow at 100 % duty, m. A firing nozzle is drawn at
#: least ``MIN_ARROW_FRACTION`` of it, so short PWM pulses stay visible.
ARROW_LENGTH_M = 0.15
MIN_ARROW_FRACTION = 0.3
#: How long a docking port's approach arrow is, m.
PORT_ARROW_M = 0.25
#: Half the side of a formation slot's square, m.
SLOT_HALF_SIZE_M = 0.04


@dataclasses.dataclass
class Batch:
    """Rows of one entity.

    Attributes:
        entity: entity path.
        archetype: the rerun archetype class (its ``columns``/``from_fields``).
        fields: archetype field -> flat per-instance array (``sum(lengths)`` long).
        times: ``(R,)`` row times on the ``sim_time`` timeline, s.
        lengths: ``(R,)`` instances per row; ``None``: one per row.
    """

    entity: str
    archetype: type
    fields: dict[str, np.ndarray]
    times: np.ndarray
    lengths: np.ndarray | None = None

    @property
    def rows(self) -> int:
        return len(self.times)


def _visible(lost: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    return np.ones(shape, bool) if lost is None else ~np.asarray(lost, bool)


def sliders(paths: Paths, meta: VizMeta, time_s, states, lost=None) -> list[Batch]:
    """Disc, centre (with the name label) and heading of every slider."""
    out = []
    visible = _visible(lost, states.shape[:2])
    heading = geo.heading_vectors(states, meta.radius_m)
    for a, name in enumerate(meta.agent_names):
        keep = visible[:, a]
        lengths = keep.astype(np.int64)
        xy = states[keep, a, :2]
        r = np.full((len(xy), 2), meta.radius_m[a])
        out.append(Batch(paths.slider(name, "body"), rr.Ellipses2D, {"centers": xy, "half_sizes": r}, time_s, lengths))
        out.append(Batch(paths.slider(name, "centre"), rr.Points2D, {"positions": xy}, time_s, lengths))
        out.append(
            Batch(paths.slider(name, "heading"), rr.Arrows2D, {"origins": xy, "vectors": heading[keep, a]}, time_s, lengths)
        )
    return out


def trails(paths: Paths, meta: VizMeta, time_s, states, lost=None, *, trail_s: float = 20.0) -> list[Batch]:
    """A polyline of the last ``trail_s`` seconds behind every slider."""
    if trail_s <= 0 or len(time_s) < 2:
        return []
    dt = float(np.median(np.diff(time_s)))
    n = int(round(trail_s / dt)) + 1
    visible = _visible(lost, states.shape[:2])
    out = []
    for a, name in enumerate(meta.agent_names):
        keep = visible[:, a]
        strips = geo.trails(states[:, a, :2], n)[keep]
        out.append(Batch(paths.slider(name, "trail"), rr.LineStrips2D, {"strips": strips}, time_s, keep.astype(np.int64)))
    return out


def thrusters(
    paths: Paths,
    meta: VizMeta,
    time_s,
    states,
    valve_open,
    lost=None,
    *,
    valve_fraction=None,
    mode: str = "control",
    arrow_length_m: float = ARROW_LENGTH_M,
    close: bool = True,
) -> list[Batch]:
    """Exhaust arrows at the nozzles that fire.

    ``mode="control"``: one row per control step at the step's start pose; a
    thruster that opens at all in the step is drawn, its arrow length growing
    with its duty (fraction of the step open). ``mode="substep"``: one row per
    substep, at a pose interpolated between the control-step states, each open
    valve at full length; rows where nothing fires twice in a row are dropped.

    Args:
        valve_open: ``(K, S, A, N)`` bool, step ``k`` starting at ``time_s[k]``.
        valve_fraction: ``(K, A, N)`` duty per step, used when ``valve_open``
            is ``None`` (control mode only).
        close: end with an empty row when the last step ends, so its arrows
            vanish (``False``: they stay, e.g. for one live step).
    """
    if valve_open is None and valve_fraction is None:
        return []
    if valve_open is None:
        if mode == "substep":
            raise ValueError("thrusters='substep' needs the per-substep valve_open, not only valve_fraction")
        K, A, N = valve_fraction.shape
        S = 1
    else:
        K, S, A, N = valve_open.shape
    visible = _visible(lost, states.shape[:2])[:K]
    if mode == "control":
        duty = valve_open.mean(axis=1) if valve_open is not None else np.asarray(valve_fraction)  # (K, A, N)
        firing = (duty > 0) & visible[..., None]
        length = arrow_length_m * (MIN_ARROW_FRACTION + (1 - MIN_ARROW_FRACTION) * duty)
        poses = states[:K, :, :3]
        times = time_s[:K]
    elif mode == "substep":
        firing = valve_open.reshape(K * S, A, N) & np.repeat(visible, S, axis=0)[..., None]
        length = np.full(firing.shape, arrow_length_m)
        poses = geo.interpolate_poses(states, K, S)
        dt = meta.control_dt_s / S
        times = (time_s[:K, None] + dt * np.arange(S)[None, :]).reshape(-1)
    else:
        raise ValueError(f"thruster mode must be 'control' or 'substep', got {mode!r}")
    origins, vectors = geo.nozzle_arrows(poses, meta.thruster_position_m, meta.nozzle_angle_rad, length)
    # One closing row: the arrows of the last step vanish when it ends.
    end_time = time_s[K] if K < len(time_s) else time_s[-1] + meta.control_dt_s
    out = []
    for a, name in enumerate(meta.agent_names):
        f = firing[:, a]  # (R, N)
        counts = f.sum(axis=1)
        keep = np.ones(len(counts), bool)
        if mode == "substep":
            prev = np.concatenate([[1], counts[:-1]])
            keep = (counts > 0) | (prev > 0)
        fields = {"origins": origins[:, a][f], "vectors": vectors[:, a][f]}
        # Flat arrays follow row order, so dropping empty rows drops no instance.
        lengths, row_times = counts[keep], times[keep]
        if close:
            lengths, row_times = np.concatenate([lengths, [0]]), np.concatenate([row_times, [end_time]])
        out.append(Batch(paths.slider(name, "thrusters"), rr.Arrows2D, fields, row_times, lengths))
    return out


def links(paths: Paths, meta: VizMeta, time_s, states, sensed=None, lost=None) -> list[Batch]:
    """Sensing links: a segment between each pair where one senses the other,
    brighter when both do. From ``sensed`` if given, else from the sensing
    range and field of view (geometry only, no dropout); nothing if neither."""
    if sensed is None:
        if meta.sensing_range_m is None:
            return []
        sensed = geo.sensing_mask(states, meta.sensing_range_m, meta.sensing_fov_rad)
    visible = _visible(lost, states.shape[:2])
    sensed = sensed & visible[:, :, None] & visible[:, None, :]
    segments, lengths, mutual = geo.link_segments(states[..., :2], sensed)
    colors = np.where(mutual[:, None], LINK_COLOR[None], LINK_ONE_WAY_COLOR[None])
    return [Batch(paths("table", "links"), rr.LineStrips2D, {"strips": segments, "colors": colors}, time_s, lengths)]


def _phase_rows(meta: VizMeta, time_s, phase):
    """Rows where the phase changes: ``(row indices, phase index per row)``."""
    if phase is None:
        phase = np.zeros(len(time_s), np.int64)
    change = np.concatenate([[True], phase[1:] != phase[:-1]])
    rows = np.nonzero(change)[0]
    return rows, phase[rows]


def task(paths: Paths, meta: VizMeta, time_s, phase=None, ports=None, slots=None, zones=None, labels=None) -> list[Batch]:
    """Docking ports, formation slots and rendezvous zones of the current phase
    (rows at each phase change), or of time-varying geometry (rows every step,
    NaN items dropped; ``labels[kind]`` names its columns)."""
    labels = labels or {}
    rows, phases = _phase_rows(meta, time_s, phase)
    n_phases = len(meta.phases)

    def per_phase(attr: str):
        items, names, lengths = [], [], []
        for p in phases:
            g = meta.phases[p] if 0 <= p < n_phases else None
            value = getattr(g, attr) if g is not None else np.zeros((0, 3 if attr != "slots" else 2))
            items.append(value)
            lab = list(getattr(g, f"{attr[:-1]}_labels")) if g is not None else []
            names.extend(lab if lab else [""] * len(value))
            lengths.append(len(value))
        width = 2 if attr == "slots" else 3
        flat = np.concatenate(items) if items else np.zeros((0, width))
        return flat.reshape(-1, width), np.asarray(names, dtype=object), np.asarray(lengths, np.int64), time_s[rows]

    def per_time(attr: str, value):
        present = ~np.isnan(value).any(axis=2)  # (T, M)
        names = list(labels.get(attr, ())) or [""] * value.shape[1]
        item_labels = np.broadcast_to(np.asarray(names, dtype=object), present.shape)[present]
        return value[present], item_labels, present.sum(axis=1).astype(np.int64), time_s

    out = []
    for attr, moving in (("ports", ports), ("slots", slots), ("zones", zones)):
        if moving is None and not any(len(getattr(g, attr)) for g in meta.phases):
            continue  # this task has none: no entity at all
        if moving is not None and (moving.size == 0 or np.isnan(moving).all()):
            continue
        flat, item_labels, lengths, times = per_time(attr, moving) if moving is not None else per_phase(attr)
        fields: dict[str, np.ndarray] = {}
        if attr == "ports":
            d = np.stack([np.cos(flat[:, 2]), np.sin(flat[:, 2])], axis=-1) * PORT_ARROW_M
            fields = {"origins": flat[:, :2] - d, "vectors": d, "colors": np.tile(PORT_COLOR, (len(flat), 1))}
            arch = rr.Arrows2D
        elif attr == "slots":
            # Squares, in the colour of the slider a slot belongs to when there
            # is one slot per agent (formation keeping), else one colour.
            colors = np.tile(SLOT_COLOR, (len(flat), 1))
            if moving is not None and moving.shape[1] == meta.n_agents:
                present = ~np.isnan(moving).any(axis=2)
                colors = np.broadcast_to(agent_colors(meta.n_agents)[None], present.shape + (3,))[present]
            fields = {"centers": flat, "half_sizes": np.full((len(flat), 2), SLOT_HALF_SIZE_M), "colors": colors}
            arch = rr.Boxes2D
        else:
            fields = {
                "centers": flat[:, :2],
                "half_sizes": np.repeat(flat[:, 2:3], 2, axis=1),
                "colors": np.tile(ZONE_COLOR, (len(flat), 1)),
            }
            arch = rr.Ellipses2D
        if attr == "ports" and any(item_labels):
            # Only arrows are labelled: the 0.41 viewer misplaces Ellipses2D
            # (and, we assume, Boxes2D) labels under the table's Y-mirroring.
            fields["labels"] = item_labels.astype(str)
        out.append(Batch(paths("table", "task", attr), arch, fields, times, lengths))
    return out


def series(paths: Paths, meta: VizMeta, time_s, states, pressure_bar=None, air_used_kg=None, metrics=None) -> list[Batch]:
    """Scalar time series: tank pressure, air used, speed, yaw rate per agent,
    and each metric (``(T,)``: one series; ``(T, A)``: one per agent)."""
    speed, yaw = geo.speeds(states)
    per_agent = {"speed_m_s": speed, "yaw_rate_deg_s": np.rad2deg(yaw)}
    if pressure_bar is not None:
        per_agent["pressure_bar"] = pressure_bar
    if air_used_kg is not None:
        per_agent["air_used_g"] = air_used_kg * 1e3
    out = []
    for key, value in per_agent.items():
        for a, name in enumerate(meta.agent_names):
            out.append(Batch(paths.series(key, name), rr.Scalars, {"scalars": value[:, a]}, time_s))
    for key, value in (metrics or {}).items():
        if value.ndim == 1:
            out.append(Batch(paths.series(key), rr.Scalars, {"scalars": value}, time_s))
        else:
            for a, name in enumerate(meta.agent_names):
                out.append(Batch(paths.series(key, name), rr.Scalars, {"scalars": value[:, a]}, time_s))
    return out


def phase_name(meta: VizMeta, index: int) -> str:
    """The name of phase ``index`` (``#index`` when unnamed or out of range)."""
    if 0 <= index < len(meta.phases) and meta.phases[index].name:
        return meta.phases[index].name
    return f"#{index}"


def phase_events(meta: VizMeta, time_s, phase) -> list[Event]:
    """One ``phase`` event at every phase change after the first time point."""
    if phase is None:
        return []
    rows, phases = _phase_rows(meta, time_s, phase)
    out = []
    for r, p in zip(rows, phases):
        name = phase_name(meta, p)
        text = f"{name} begins" if r > 0 else f"{name} (start)"
        out.append(Event(float(time_s[r]), "phase", text, "INFO"))
    return out


def events(paths: Paths, items) -> list[Batch]:
    """The event log: one ``TextLog`` row per event."""
    items = sorted(items, key=lambda e: e.time_s)
    if not items:
        return []
    fields = {
        "text": np.asarray([f"{e.kind}: {e.text}" for e in items]),
        "level": np.asarray([e.level for e in items]),
    }
    return [Batch(paths.events, rr.TextLog, fields, np.asarray([e.time_s for e in items], np.float64))]


#: Radius of a contact or latch marker, m.
MARKER_RADIUS_M = 0.03


def markers(paths: Paths, items) -> list[Batch]:
    """Contact events and latches as labelled points where they happened: the
    row at each such event shows every one so far (the log has the text)."""
    placed = sorted((e for e in items if e.position_m is not None), key=lambda e: e.time_s)
    if not placed:
        return []
    xy = np.asarray([e.position_m for e in placed], np.float64)
    color = np.asarray([LATCH_COLOR if e.kind == "latch" else CONTACT_COLOR for e in placed], np.uint8)
    label = np.asarray([e.label or e.kind for e in placed])
    rows = [np.arange(k + 1) for k in range(len(placed))]
    idx = np.concatenate(rows)
    fields = {
        "positions": xy[idx],
        "radii": np.full(len(idx), MARKER_RADIUS_M),
        "colors": color[idx],
        "labels": label[idx],
    }
    lengths = np.asarray([len(r) for r in rows], np.int64)
    return [Batch(paths.contacts, rr.Points2D, fields, np.asarray([e.time_s for e in placed], np.float64), lengths)]
