"""The body of ``formation sweep`` (its parser: ``formation.commands.sweep``)."""

from __future__ import annotations

import sys
from pathlib import Path

from formation.sweep import make_spec, run_sweep
from formation.sweep.spec import parse_ids
from formation.sweep.stats import format_summary
from formation.viz.sweep_record import record_rerun


def run(args) -> int:
    # formation.commands.sweep.check has checked the scenario's name, --record-run,
    # --rerun and --address before JAX was imported.
    spec = make_spec(
        args.scenario, runs=args.runs, seed=args.seed, vary=tuple(args.vary), policy=args.policy,
        chunk_size=args.chunk_size,
    )
    trajectories = parse_ids(args.trajectories, spec.n_runs)
    result = run_sweep(
        spec, args.out, backend=args.backend, address=args.address, num_cpus=args.num_cpus,
        resume=args.resume, trajectories=trajectories, progress=not args.quiet,
        connect_timeout_s=args.connect_timeout,
    )
    print(format_summary(result.summary))
    print(f"\nwrote {result.path} ({spec.n_runs} rows; {result.timing_line()})")
    if result.trajectories_path:
        print(f"wrote {result.trajectories_path} (trajectories of runs {args.trajectories})")
    if args.record_run is not None:

        rrd = Path(args.rerun) if args.rerun else Path(args.out).with_name(f"{Path(args.out).stem}.run{args.record_run}.rrd")
        msg = record_rerun(spec, args.record_run, rrd, progress=not args.quiet)
        print(msg, file=sys.stderr if msg.startswith("skipped") else sys.stdout)
    return 0
