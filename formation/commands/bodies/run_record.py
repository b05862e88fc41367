"""The body of ``formation run --rerun/--spawn``: fly and print as
:mod:`formation.commands.bodies.run` does, then record the run to rerun
(its parser: ``formation.commands.run``, which picks this body)."""

from __future__ import annotations

import argparse
from pathlib import Path

from formation.commands.bodies import run as plain
from formation.progress import status_line
from formation.viz import record_rollout
from formation.viz.recorder import display_available
from formation.viz.runs import run_recording_id


def run(args: argparse.Namespace) -> int:
    scenario, out = plain.fly_and_print(args, record=True)
    path = args.rerun
    if args.spawn and path is None and not display_available():
        path = Path(f"{scenario.name}.seed{args.seed}.run{args.run}.rrd")  # keep what --spawn would show
    with status_line(f"writing the recording of run {args.run}"):
        path = record_rollout(out, scenario, path=path, spawn=args.spawn,
                              recording_id=run_recording_id(scenario.name, args.seed, args.run))
    if path is not None:
        print(f"\nrecorded to {path}")
    return plain.exit_status(out)
