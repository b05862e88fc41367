"""``formation view``: rerun recording of chosen runs of a sweep (docs/visualization.md)."""

from __future__ import annotations

import argparse

from formation.commands import args as args_

EPILOG = """\
examples:
  formation view docking.parquet --runs 0,5,9               # re-fly runs 0, 5, 9 -> docking.view.rrd
  formation view docking.parquet --failed 3 --spawn         # the first 3 failed runs, live viewer
  formation view docking.parquet --runs 5 --stored          # from docking.trajectories.parquet

Runs are re-flown from their keys fold_in(PRNGKey(seed), i) with the sweep's
stored scenario, --vary and --policy, so they are the sweep's runs. Several
runs go into one recording under the entity roots run_<id>, one viewer tab each.
Open the file with: rerun FILE.rrd. Without a display, --spawn warns and
only writes the file.
"""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "view",
        help="rerun recording of chosen runs of a sweep (re-flown from their seeds)",
        description="Re-fly chosen runs of a sweep from their stored seeds and write one rerun "
        "recording with a run per entity root and tab.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("results", help="a results file written by formation sweep (.parquet)")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--runs", metavar="IDS", help="run ids, e.g. 0,5,10-12")
    which.add_argument("--failed", type=args_.positive_int, metavar="K", help="the first K failed runs")
    p.add_argument("--out", type=args_.output_file, default=None, metavar="FILE.rrd", help="recording to write (default <stem>.view.rrd)")
    p.add_argument("--spawn", action="store_true", help="also stream to a new native viewer")
    p.add_argument("--stored", action="store_true",
                   help="draw the stored <stem>.trajectories.parquet instead of re-flying "
                   "(no contacts or task metrics in those)")
    p.add_argument("--trail-s", type=args_.positive_float, default=20.0, metavar="S", help="trail length behind each slider, s")
    p.set_defaults(func=run)


def select_runs(columns, runs: str | None, failed: int | None) -> list[int]:
    """Run ids from ``--runs`` or ``--failed`` (``ValueError`` naming the problem)."""
    import numpy as np

    from formation.sweep.spec import parse_ids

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
    from pathlib import Path

    from formation.progress import status_line
    from formation.viz.runs import record_sweep_runs, spec_from_results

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
    from formation.sweep.runner import prepare
    from formation.sweep.store import trajectories_path
    from formation.viz import record
    from formation.viz.adapters import meta_from_scenario
    from formation.viz.runs import run_recording_id, run_root, trajectory_from_table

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
    import pyarrow.parquet as pq

    from formation.sweep.store import table_columns

    return table_columns(pq.read_table(path)), {}
