"""Recordings of scenario runs: rollout outputs, sweep runs by seed, stored trajectories.

* :func:`record_rollout` -- what ``formation run SCENARIO --rerun out.rrd`` /
  ``--spawn`` calls with the outputs of ``formation.rollout.run_batch(...,
  record=True)``.
* :func:`record_sweep_runs` -- re-fly runs of a sweep from their keys
  (``fold_in(PRNGKey(seed), i)``, the same runs as the sweep) and record them.
* :func:`spec_from_results` -- the :class:`~formation.sweep.SweepSpec` stored in
  a results file's metadata.
* :func:`trajectory_from_table` -- one run of a sweep's stored
  ``<stem>.trajectories.parquet`` (no re-simulation, fewer layers).

Several runs in one recording go under separate entity roots ``run_<id:04d>``,
each with its own tab in the blueprint (``docs/visualization.md``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from formation.params import PAPER_DIAMETER_M
from formation.sweep import SweepSpec, read_results
from formation.sweep.runner import ChunkRunner
from formation.viz.adapters import _air_used_kg, _rising, events_from_steps, meta_from_scenario, trajectory_from_rollout
from formation.viz.recorder import record
from formation.viz.task_geometry import task_geometry
from formation.viz.types import VizTrajectory


def run_recording_id(scenario_name: str, seed: int, run_ids) -> str:
    """The recording id of runs of a scenario: the same runs give the same id
    (the viewer merges recordings of one id), e.g. ``docking_v1-seed0-run5``."""
    ids = [int(run_ids)] if np.ndim(run_ids) == 0 else [int(i) for i in run_ids]
    return f"{scenario_name}-seed{int(seed)}-run{','.join(str(i) for i in ids)}"


def run_root(run_id: int) -> str:
    """Entity root of run ``run_id`` in a multi-run recording."""
    return f"run_{int(run_id):04d}"


def record_rollout(
    outputs: dict,
    scenario,
    *,
    path: str | os.PathLike | None = None,
    spawn: bool = False,
    runs: Sequence[int] | None = None,
    run_ids: Sequence[int] | None = None,
    recording_id: str | None = None,
    trail_s: float = 20.0,
) -> Path | None:
    """Record rollout outputs (``record=True``) of a scenario.

    Args:
        outputs: ``run_batch`` (leading run axis) or ``run_one`` outputs.
        scenario: the scenario flown.
        path: ``.rrd`` to write; spawn: also stream to a new viewer.
        runs: indices along the run axis to record (default: all).
        run_ids: the runs' ids, for the entity roots (default: ``runs``).
        recording_id: fixed recording id (random by default).
        trail_s: trail length, s.

    Returns:
        The path written (``None`` when only spawning). One run is recorded at
        the top level; several under ``run_<id>`` roots.
    """
    meta = meta_from_scenario(scenario)
    if np.ndim(outputs["traj/state"]) == 3:  # run_one: no run axis
        return record(trajectory_from_rollout(outputs, scenario), meta, path=path, spawn=spawn,
                      recording_id=recording_id, trail_s=trail_s)
    n = np.shape(outputs["traj/state"])[0]
    runs = list(range(n)) if runs is None else [int(r) for r in runs]
    ids = runs if run_ids is None else [int(i) for i in run_ids]
    if len(ids) != len(runs):
        raise ValueError(f"record_rollout: {len(runs)} runs but {len(ids)} run ids")
    if len(runs) == 1:
        trajectories = {"": trajectory_from_rollout(outputs, scenario, runs[0])}
    else:
        trajectories = {run_root(i): trajectory_from_rollout(outputs, scenario, r) for r, i in zip(runs, ids)}
    return record(trajectories, meta, path=path, spawn=spawn, recording_id=recording_id, trail_s=trail_s)


def spec_from_results(path: str | os.PathLike):
    """``(SweepSpec, columns)`` of a sweep's results file.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file lacks the sweep metadata.
    """
    columns, meta = read_results(path)
    if "scenario" not in meta or "sweep" not in meta:
        raise ValueError(f"{path}: no formation.scenario / formation.sweep metadata; cannot re-fly its runs")
    args = json.loads(meta["sweep"])
    spec = SweepSpec(
        scenario_text=meta["scenario"],
        scenario_name=meta.get("scenario_name", args.get("scenario_name", "scenario")),
        n_runs=int(args.get("runs", len(columns["run_id"]))),
        seed=int(args.get("seed", 0)),
        vary=tuple(args.get("vary", ())),
        policy=args.get("policy"),
        x64=bool(args.get("x64", False)),
        scenario_source=f"{path} (stored scenario)",
    )
    return spec, columns


def record_sweep_runs(
    spec,
    run_ids: Sequence[int],
    *,
    path: str | os.PathLike | None = None,
    spawn: bool = False,
    recording_id: str | None = None,
    trail_s: float = 20.0,
) -> Path | None:
    """Re-fly runs of a sweep from their keys and record them.

    Args:
        spec: the sweep (e.g. from :func:`spec_from_results`).
        run_ids: run ids ``i`` (keys ``fold_in(PRNGKey(seed), i)``).
        path, spawn, recording_id, trail_s: as in :func:`record_rollout`.
    """
    runner = ChunkRunner(spec)
    ids = np.asarray(sorted(set(int(i) for i in run_ids)), np.int64)
    out = runner.run_ids(ids, record=True)
    return record_rollout(out, runner.scenario, path=path, spawn=spawn, run_ids=ids,
                          recording_id=recording_id or run_recording_id(spec.scenario_name, spec.seed, ids),
                          trail_s=trail_s)


def trajectory_from_table(columns: dict[str, np.ndarray], run_id: int, scenario) -> VizTrajectory:
    """One run of a stored trajectories table (``formation sweep --trajectories``).

    The long table has one row per (run, step, agent). It holds states,
    pressure, valve duty, phase and the grounded / lost / edge flags, but no
    contacts or task metrics: collisions and metric plots are missing from
    such a recording (re-fly the run for those). It ends with the run.
    """
    rows = np.flatnonzero(np.asarray(columns["run_id"]) == run_id)
    if rows.size == 0:
        raise ValueError(f"run {run_id} is not in the stored trajectories")
    names = list(scenario.agent_names)
    a = len(names)
    step = np.asarray(columns["step"])[rows]
    agent = np.asarray(columns["agent"])[rows]
    order = np.lexsort((np.asarray([names.index(x) for x in agent]), step))
    rows = rows[order]
    # The stored table runs to the scenario's duration; the recording ends
    # with the run (the first step marked done), as a re-flown one does.
    done = np.asarray(columns["done"], bool)[rows].reshape(-1, a)[:, 0]
    if done.any():
        rows = rows[: (int(np.argmax(done)) + 1) * a]
    T = rows.size // a

    def col(name, dtype=np.float64):
        return np.asarray(columns[name])[rows].astype(dtype).reshape(T, a)

    states = np.stack([col(n) for n in ("x_m", "y_m", "theta_rad", "v_x_m_s", "v_y_m_s", "r_rad_s")], axis=-1)
    time_s = col("time_s")[:, 0]
    n_thr = sum(1 for k in columns if k.startswith("valve_open_fraction.T"))
    duty = np.stack([col(f"valve_open_fraction.T{k + 1}") for k in range(n_thr)], axis=-1)[1:]
    pressure = col("pressure_bar")
    events = events_from_steps(
        time_s[1:], names, edge_hit=col("edge_hit", bool)[1:],
        newly_grounded=_rising(col("grounded", bool))[1:], newly_lost=_rising(col("lost", bool))[1:],
    )
    # Stored phase at step j is the phase of the step that ended there; shift
    # it to the step that starts there (the recorder's convention).
    phase = col("phase", np.int64)[:, 0]
    phase = np.concatenate([phase[1:], phase[-1:]])
    ports, slots, zones, labels = task_geometry(
        scenario.phases, time_s, states, phase, np.full(a, PAPER_DIAMETER_M / 2), names
    )
    return VizTrajectory(
        time_s=time_s, states=states, valve_fraction=duty, pressure_bar=pressure,
        air_used_kg=_air_used_kg(pressure), phase=phase, lost=col("lost", bool), events=events,
        ports=ports, slots=slots, zones=zones, task_labels=labels,
    )
