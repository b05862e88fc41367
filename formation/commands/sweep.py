"""``formation sweep``: Monte Carlo over dispersed runs of a scenario (docs/sweeps.md)."""

from __future__ import annotations

import argparse

from formation.commands import args as args_
from formation.commands import deferred
from formation.inputs import CONNECT_TIMEOUT_S, probe, resolve

EPILOG = """\
dispersions (--vary, repeatable; docs/sweeps.md):
  NAME is a scenario field as written in the TOML file, dotted; agents by name,
  index or *, array elements by [i]:
    agents.chaser.mass_kg=normal(4.436,0.05)   table.tilt_mrad=uniform(0,1)
    agents.*.pressure_bar=uniform(150,200)     agents.0.position_m[0]=uniform(0.8,1.2)
  DIST is uniform(a,b), normal(mu,sigma) (truncated at 3 sigma) or a fixed TOML
  value (a number, an array such as [3]). Quote the argument in the shell.

examples:
  formation sweep docking_v1 --runs 1000 --seed 0 --out docking.parquet --record-run 0
  formation sweep docking_v1 --runs 10000 --backend ray --vary "agents.*.pressure_bar=uniform(150,200)" --out d.parquet
  formation sweep docking_v1 --runs 10000 --out d.parquet --resume     # after Ctrl-C or a crash
  formation report d.parquet --figures figures/
"""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="Monte Carlo sweep of a scenario (local or Ray), results to Parquet",
        description="Fly N dispersed runs of a scenario in batched chunks, save them to Parquet "
        "and print the success rates (Wilson 95% CI) and metric quantiles.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", help="scenario file (.toml) or bundled scenario name")
    p.add_argument("--runs", type=args_.positive_int, default=100, metavar="N", help="number of runs (default 100)")
    p.add_argument("--seed", type=args_.seed, default=0, metavar="S",
                   help="sweep seed in [0, 2**32); run i uses fold_in(PRNGKey(S), i)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=DIST",
                   help="set a scenario field to a distribution or value (repeatable; below)")
    p.add_argument("--policy", default=None, metavar="NAME", help="fly every agent with this policy")
    p.add_argument("--chunk-size", type=args_.positive_int, default=None, metavar="K",
                   help="runs per batched chunk (default: about N/10, 128 to 1024, evened out)")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", default=None, metavar="ADDR", help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--connect-timeout", type=args_.positive_float, default=None, metavar="S",
                   help=f"give up on --address after S seconds (default {CONNECT_TIMEOUT_S:g})")
    p.add_argument("--threads", type=args_.positive_int, default=None, metavar="K",
                   help="local backend: chunks flown at once (default $FORMATION_SWEEP_THREADS, "
                   "else the usable CPUs, at most 4; 1: one at a time)")
    p.add_argument("--num-cpus", type=args_.positive_int, default=None, metavar="C", help="CPUs of a local Ray (default: all)")
    p.add_argument("--resume", action="store_true", help="continue the interrupted sweep in OUT.parts/")
    p.add_argument("--trajectories", default=None, metavar="IDS",
                   help="record these runs' trajectories, e.g. 0,5,10-12, to <stem>.trajectories.parquet")
    p.add_argument("--record-run", type=args_.nonnegative_int, default=None, metavar="I", help="write a rerun recording of run I")
    p.add_argument("--rerun", type=args_.output_file, default=None, metavar="FILE.rrd", help="where --record-run writes (default <stem>.run<I>.rrd)")
    p.add_argument("--out", type=args_.output_file, required=True, metavar="FILE.parquet", help="results file")
    p.add_argument("--quiet", action="store_true", help="no progress bar or status lines")
    p.set_defaults(func=deferred("sweep", check, body=lambda a: "sweep" if a.record_run is None else "sweep_record"))


def check(args) -> None:
    """Before JAX: the scenario is a file or a bundled name, ``--record-run`` /
    ``--rerun`` fit ``--runs``, and something answers at ``--address``
    (the sweep then probes it once more before it joins)."""
    resolve(args.scenario)
    if args.record_run is not None and not 0 <= args.record_run < args.runs:
        raise ValueError(f"--record-run {args.record_run} is outside 0..{args.runs - 1}")
    if args.rerun and args.record_run is None:
        raise ValueError("--rerun needs --record-run I")
    if args.backend == "ray" and args.address:
        probe(args.address, args.connect_timeout)
