"""Batch recording of simulated runs into a rerun ``.rrd`` (or a live viewer).

Simulate first, then record: everything here runs on host NumPy arrays after
the (jitted) rollout has finished. Each entity's whole history goes out in one
``rr.send_columns`` call on the ``sim_time`` timeline (a duration in seconds);
styles, the table and its transform are logged once, static.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr

from formation.viz import geometry as geo
from formation.viz import layers
from formation.viz.blueprint import make_blueprint
from formation.viz.entities import (
    BASE_SERIES,
    TABLE_COLOR,
    THRUSTER_COLOR,
    TIMELINE,
    Paths,
    agent_colors,
)
from formation.viz.types import VizMeta, VizTrajectory

#: Default application id of recordings (the viewer groups recordings by it).
APPLICATION_ID = "formation"


def log_static(recording: rr.RecordingStream, meta: VizMeta, paths: Paths) -> None:
    """The table, its Y-up transform and the per-entity styles, all static.

    Rerun's 2D view draws Y down; the ``table`` entity carries a rotation of
    180 deg about X plus a shift of the table height, so the table frame's Y
    points up on screen while every logged coordinate stays a table coordinate.
    """
    w, h = meta.table_size_m
    recording.log(
        paths.table,
        rr.Transform3D(translation=[0.0, h, 0.0], rotation_axis_angle=rr.RotationAxisAngle(axis=[1, 0, 0], degrees=180)),
        static=True,
    )
    recording.log(
        paths("table", "edges"),
        rr.LineStrips2D([geo.table_outline(w, h)], colors=[TABLE_COLOR], radii=[0.01]),
        static=True,
    )
    for color, name in zip(agent_colors(meta.n_agents), meta.agent_names):
        recording.log(paths.slider(name, "body"), rr.Ellipses2D.from_fields(colors=[color], line_radii=[0.008]), static=True)
        recording.log(
            paths.slider(name, "centre"),
            rr.Points2D.from_fields(colors=[color], radii=[0.015], labels=[name], show_labels=True),
            static=True,
        )
        recording.log(paths.slider(name, "heading"), rr.Arrows2D.from_fields(colors=[color], radii=[0.008]), static=True)
        recording.log(
            paths.slider(name, "trail"), rr.LineStrips2D.from_fields(colors=[[*color, 160]], radii=[0.004]), static=True
        )
        recording.log(
            paths.slider(name, "thrusters"), rr.Arrows2D.from_fields(colors=[THRUSTER_COLOR], radii=[0.006]), static=True
        )
    recording.log(paths("table", "links"), rr.LineStrips2D.from_fields(radii=[0.003]), static=True)


def log_series_styles(recording: rr.RecordingStream, meta: VizMeta, paths: Paths, series_keys, metrics) -> None:
    """Static line names and colours of the plots (one line per agent)."""
    colors = agent_colors(meta.n_agents)
    for key in series_keys:
        value = metrics.get(key)
        if value is not None and value.ndim == 1:
            recording.log(paths.series(key), rr.SeriesLines(names=[key], colors=[[230, 230, 230]], widths=[1.5]), static=True)
            continue
        for color, name in zip(colors, meta.agent_names):
            recording.log(paths.series(key, name), rr.SeriesLines(names=[name], colors=[color], widths=[1.5]), static=True)


def send(recording: rr.RecordingStream, batch: layers.Batch) -> None:
    """One batch as one ``send_columns`` call."""
    columns = batch.archetype.columns(**batch.fields)
    if batch.lengths is not None:
        columns = columns.partition(np.asarray(batch.lengths, np.int64))
    recording.send_columns(
        batch.entity, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(batch.times, np.float64))], columns=columns
    )


def series_keys(trajectory: VizTrajectory) -> list[str]:
    """Plot series a trajectory produces: metrics first, then the base series."""
    keys = list(trajectory.metrics)
    for key in BASE_SERIES:
        if key == "pressure_bar" and trajectory.pressure_bar is None:
            continue
        if key == "air_used_g" and trajectory.air_used_kg is None:
            continue
        keys.append(key)
    return keys


def log_trajectory(
    recording: rr.RecordingStream,
    trajectory: VizTrajectory,
    meta: VizMeta,
    *,
    root: str = "",
    trail_s: float = 20.0,
    thrusters: str = "control",
    arrow_length_m: float = layers.ARROW_LENGTH_M,
    close_thrusters: bool = True,
) -> None:
    """Log one run under ``root`` into an open recording.

    Args:
        recording: where to log.
        trajectory: the run.
        meta: its table, agents and task geometry.
        root: entity root (``""``: top level; e.g. ``"run_0005"`` for one of several).
        trail_s: trail length behind each slider, s (0: none).
        thrusters: ``"control"`` (one row per control step, arrow length grows
            with duty) or ``"substep"`` (every valve transition, full length).
        arrow_length_m: exhaust arrow at 100 % duty, m.
        close_thrusters: clear the arrows when the last recorded step ends
            (``False`` keeps them, for a recording cut in the middle of a run).
    """
    if trajectory.n_agents != meta.n_agents:
        raise ValueError(f"trajectory has {trajectory.n_agents} agents, meta names {meta.n_agents}")
    for name in ("valve_open", "valve_fraction"):
        value = getattr(trajectory, name)
        if value is not None and value.shape[-1] != meta.n_thrusters:
            raise ValueError(f"{name} has {value.shape[-1]} thrusters, the meta's layout has {meta.n_thrusters}")
    paths = Paths(root)
    tr = trajectory
    t, s = tr.time_s, tr.states
    keys = series_keys(tr)
    log_static(recording, meta, paths)
    log_series_styles(recording, meta, paths, keys, tr.metrics)
    batches = [
        *layers.sliders(paths, meta, t, s, tr.lost),
        *layers.trails(paths, meta, t, s, tr.lost, trail_s=trail_s),
        *layers.thrusters(
            paths, meta, t, s, tr.valve_open, tr.lost,
            valve_fraction=tr.valve_fraction, mode=thrusters, arrow_length_m=arrow_length_m, close=close_thrusters,
        ),
        *layers.links(paths, meta, t, s, tr.sensed, tr.lost),
        *layers.task(paths, meta, t, tr.phase, tr.ports, tr.slots, tr.zones, tr.task_labels),
        *layers.series(paths, meta, t, s, tr.pressure_bar, tr.air_used_kg, tr.metrics),
    ]
    event_items = list(tr.events)
    if not any(e.kind == "phase" for e in event_items):
        event_items += layers.phase_events(meta, t, tr.phase)
    batches += layers.events(paths, event_items)
    batches += layers.markers(paths, event_items)
    for batch in batches:
        send(recording, batch)


def record_arrays(
    recording: rr.RecordingStream,
    meta: VizMeta,
    time_s: np.ndarray,
    states: np.ndarray,
    *,
    root: str = "",
    trail_s: float = 20.0,
    thrusters: str = "control",
    **arrays,
) -> None:
    """Log one run given as bare arrays (the fields of :class:`VizTrajectory`).

    Args:
        recording: an open ``rr.RecordingStream``.
        meta: agents, table, thruster layout.
        time_s: ``(T,)``; states: ``(T, A, 6)``.
        root, trail_s, thrusters: as in :func:`log_trajectory`.
        **arrays: ``valve_open``, ``valve_fraction``, ``pressure_bar``, ``air_used_kg``, ``phase``,
            ``sensed``, ``lost``, ``metrics``, ``events``, ``ports``, ``slots``, ``zones``.
    """
    trajectory = VizTrajectory(time_s=time_s, states=states, **arrays)
    log_trajectory(recording, trajectory, meta, root=root, trail_s=trail_s, thrusters=thrusters)


def viewer_executable() -> str | None:
    """The ``rerun`` viewer binary: on ``PATH``, else the one bundled with
    rerun-sdk (``rerun_cli``), so spawning works without an activated venv."""
    import shutil

    found = shutil.which("rerun")
    if found:
        return found
    try:
        import rerun_cli
    except ImportError:
        return None
    bundled = Path(rerun_cli.__file__).with_name("rerun")
    return str(bundled) if bundled.exists() else None


class ViewerWarning(UserWarning):
    """A viewer could not be spawned; the recording still goes to its file."""


def display_available() -> bool:
    """Whether a native viewer can open a window here (on Linux: an X11 or
    Wayland display is set; elsewhere assumed)."""
    if not sys.platform.startswith("linux"):
        return True
    return any(os.environ.get(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def _spawn_or_warn(spawn: bool, path) -> bool:
    """``spawn`` unless there is no display: then warn (naming the file) and go on without it.

    Raises:
        ValueError: no display and no file to write instead.
    """
    if not spawn or display_available():
        return spawn
    if path is None:
        raise ValueError("--spawn: no display to open a viewer on (DISPLAY is not set); record to a file instead")
    warnings.warn(ViewerWarning(f"--spawn: no display (DISPLAY is not set), so no viewer; the recording is "
                                f"written to {path}: open it with `rerun {path}` where there is a display"))
    return False


def open_recording(
    *,
    path: str | os.PathLike | None = None,
    spawn: bool = False,
    recording_id: str | None = None,
    application_id: str = APPLICATION_ID,
    blueprint=None,
) -> rr.RecordingStream:
    """A recording stream writing to ``path`` and/or a spawned viewer.

    Raises:
        ValueError: neither a path nor ``spawn``.
    """
    if path is None and not spawn:
        raise ValueError("record: give a path for the .rrd, or spawn=True for a live viewer")
    spawn = _spawn_or_warn(spawn, path)
    recording = rr.RecordingStream(application_id, recording_id=recording_id)
    sinks = []
    if spawn:
        rr.spawn(connect=False, recording=recording, executable_path=viewer_executable())
        sinks.append(rr.GrpcSink())
    if path is not None:
        if not Path(path).parent.is_dir():
            raise FileNotFoundError(f"{path}: the directory {Path(path).parent} does not exist")
        sinks.append(rr.FileSink(str(path)))
    recording.set_sinks(*sinks, default_blueprint=blueprint)
    return recording


def record(
    trajectory: VizTrajectory | Mapping[str, VizTrajectory],
    meta: VizMeta | Mapping[str, VizMeta],
    *,
    path: str | os.PathLike | None = None,
    spawn: bool = False,
    recording_id: str | None = None,
    application_id: str = APPLICATION_ID,
    blueprint: bool = True,
    trail_s: float = 20.0,
    thrusters: str = "control",
) -> Path | None:
    """Record one run, or several under separate entity roots, with a blueprint.

    Args:
        trajectory: one run, or ``{root: run}`` (e.g. ``{"run_0005": ...}``),
            each drawn in its own tab.
        meta: the table and agents; one for all runs, or ``{root: meta}``.
        path: ``.rrd`` file to write.
        spawn: also stream to a freshly spawned native viewer.
        recording_id: fixed id (the viewer merges data of equal ids);
            random when ``None``.
        application_id: viewer application id.
        blueprint: send the default layout (table beside plots).
        trail_s, thrusters: as in :func:`log_trajectory`.

    Returns:
        ``path`` as a ``Path`` (``None`` when only spawning).
    """
    runs = dict(trajectory) if isinstance(trajectory, Mapping) else {"": trajectory}
    if not runs:
        raise ValueError("record: no runs given")
    metas = {root: (meta[root] if isinstance(meta, Mapping) else meta) for root in runs}
    layout = make_blueprint([(root, metas[root], series_keys(tr)) for root, tr in runs.items()]) if blueprint else None
    spawn = _spawn_or_warn(spawn, path)
    # Written under a temporary name and moved into place once complete, so a
    # crash or Ctrl-C never leaves a half recording under the final name.
    tmp = None if path is None else Path(path).with_name(f".{Path(path).name}.tmp-{os.getpid()}")
    recording = open_recording(
        path=tmp, spawn=spawn, recording_id=recording_id, application_id=application_id, blueprint=layout
    )
    try:
        for root, tr in runs.items():
            log_trajectory(recording, tr, metas[root], root=root, trail_s=trail_s, thrusters=thrusters)
        try:
            recording.flush()
        except RuntimeError as exc:  # the spawned viewer went away (or never came up)
            if not spawn:
                raise
            warnings.warn(ViewerWarning(f"--spawn: the viewer did not connect ({exc}); the file is kept"))
        recording.disconnect()
        if tmp is not None:
            os.replace(tmp, path)
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
    return Path(path) if path is not None else None
