"""``formation view``: rerun recording of chosen runs of a sweep (docs/visualization.md)."""

from __future__ import annotations

import argparse

from formation.commands import args as args_
from formation.commands import deferred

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
    p.set_defaults(func=deferred("view"))
