"""The body of ``formation sweep --record-run I``: sweep as
:mod:`formation.commands.bodies.sweep` does, then record run ``I`` to rerun
(its parser: ``formation.commands.sweep``, which picks this body)."""

from __future__ import annotations

import sys
from pathlib import Path

from formation.commands.bodies import sweep as plain
from formation.viz.sweep_record import record_rerun


def run(args) -> int:
    spec = plain.sweep(args)
    out = Path(args.out)
    rrd = Path(args.rerun) if args.rerun else out.with_name(f"{out.stem}.run{args.record_run}.rrd")
    msg = record_rerun(spec, args.record_run, rrd, progress=not args.quiet)
    print(msg, file=sys.stderr if msg.startswith("skipped") else sys.stdout)
    return 0
