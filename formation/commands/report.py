"""``formation report``: the summary of a sweep's results file, and figures."""

from __future__ import annotations

from formation.commands import args as args_
from formation.commands import deferred


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="summary table (and PNG figures) of a sweep's results file",
        description="Print the summary of a results file written by formation sweep; "
        "with --figures, also draw success against each dispersed parameter and "
        "histograms of time to success and air used; --vs NAME draws success against one "
        "swept condition with Wilson 95% intervals.",
    )
    p.add_argument("results", help="results file (.parquet) from formation sweep")
    p.add_argument("--figures", type=args_.output_dir, default=None, metavar="DIR", help="write sweep_*.png figures here")
    p.add_argument("--vs", action="append", default=[], metavar="NAME",
                   help="also draw success against this dispersed parameter (repeatable; e.g. table.tilt_mrad, "
                   "or a unique ending such as tilt_mrad): sweep_success_vs_<name>.png in equal-width bins")
    p.add_argument("--bins", type=args_.positive_int, default=8, metavar="N", help="equal-width bins of --vs (default 8)")
    p.set_defaults(func=deferred("report"))
