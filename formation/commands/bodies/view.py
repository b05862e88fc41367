"""The body of ``formation view`` (its parser: ``formation.commands.view``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from formation.progress import status_line
from formation.sweep.runner import prepare
from formation.sweep.spec import parse_ids
from formation.sweep.store import table_columns, trajectories_path
from formation.viz import record
from formation.viz.adapters import meta_from_scenario
from formation.viz.runs import (
    record_sweep_runs,
    run_recording_id,
    run_root,
    spec_from_results,
    trajectory_from_table,
)


def select_runs(columns, runs: str | None, failed: int | None) -> list[int]:
    """Run ids from ``--runs`` or ``--failed`` (``ValueError`` naming the problem)."""
    n = len(columns["run_id"])
    if failed is not None:
        if failed < 1:
            raise ValueError(f"--failed must be a positive count, got {failed}")
        bad = np.asarray(columns["run_id"])[~np.asarray(columns["success"], bool)]
        if bad.size == 0:
            raise ValueError("--failed: every run of this sweep succeeded")
        return [int(i) for i in np.sort(bad)[:failed]]
    try:
        ids = parse_ids(runs, n)
    except ValueError as exc:
        raise ValueError(str(exc).replace("--trajectories", "--runs")) from None
    if not ids:
        raise ValueError("--runs: no run ids given")
    return sorted(ids)


def run(args) -> int:
    results = Path(args.results)
    spec, columns = spec_from_results(results)
    ids = select_runs(columns, args.runs, args.failed)
    out = Path(args.out) if args.out else results.with_name(f"{results.stem}.view.rrd")
    runs = ",".join(str(i) for i in ids)
    if args.stored:
        with status_line(f"recording the stored runs {runs}"):
            path = _record_stored(results, spec, ids, out, spawn=args.spawn, trail_s=args.trail_s)
    else:
        with status_line(f"re-flying runs {runs} (compile, then flight) and recording them"):
            path = record_sweep_runs(spec, ids, path=out, spawn=args.spawn, trail_s=args.trail_s)
    ok = {int(i): bool(s) for i, s in zip(columns["run_id"], columns["success"])}
    shown = ", ".join(f"{i} ({'success' if ok.get(i) else 'failure'})" for i in ids)
    print(f"wrote {path}: runs {shown}; open it with `rerun {path}`")
    return 0


def _record_stored(results, spec, ids, out, *, spawn, trail_s):
    stored = trajectories_path(results)
    if not stored.exists():
        raise FileNotFoundError(f"no stored trajectories {stored}; sweep with --trajectories, or drop --stored")
    columns, _ = read_results_any(stored)
    scenario = prepare(spec)
    runs = {run_root(i) if len(ids) > 1 else "": trajectory_from_table(columns, i, scenario) for i in ids}
    return record(runs, meta_from_scenario(scenario), path=out, spawn=spawn, trail_s=trail_s,
                  recording_id=run_recording_id(spec.scenario_name, spec.seed, ids))


def read_results_any(path):
    """Columns of any Parquet file written by the sweep (results or trajectories)."""
    return table_columns(pq.read_table(path)), {}
