"""The body of ``formation sweep`` (its parser: ``formation.commands.sweep``).

With ``--record-run`` the body is :mod:`formation.commands.bodies.sweep_record`,
which sweeps with :func:`sweep` and then records the run; so a sweep that
records nothing does not import rerun (about 0.45 s of CPU).
"""

from __future__ import annotations

from formation.sweep import make_spec, run_sweep
from formation.sweep.spec import parse_ids
from formation.sweep.stats import format_summary


def run(args) -> int:
    sweep(args)
    return 0


def sweep(args):
    """Fly the sweep and print its summary; returns its :class:`~formation.sweep.SweepSpec`."""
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
        connect_timeout_s=args.connect_timeout, threads=args.threads,
    )
    print(format_summary(result.summary))
    print(f"\nwrote {result.path} ({spec.n_runs} rows; {result.timing_line()})")
    if result.trajectories_path:
        print(f"wrote {result.trajectories_path} (trajectories of runs {args.trajectories})")
    return spec
