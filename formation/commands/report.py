"""``formation report``: the summary of a sweep's results file, and figures."""

from __future__ import annotations

from formation.commands import args as args_


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="summary table (and PNG figures) of a sweep's results file",
        description="Print the summary of a results file written by formation sweep; "
        "with --figures, also draw success against each dispersed parameter and "
        "histograms of time to success and air used.",
    )
    p.add_argument("results", help="results file (.parquet) from formation sweep")
    p.add_argument("--figures", type=args_.output_dir, default=None, metavar="DIR", help="write sweep_*.png figures here")
    p.set_defaults(func=run)


def run(args) -> int:
    from formation.sweep.core import title_for
    from formation.sweep.stats import format_summary, summarize
    from formation.sweep.store import SUMMARY_COLUMNS, read_results

    columns, meta = read_results(args.results, required=SUMMARY_COLUMNS)
    print(format_summary(summarize(columns, title_for(meta))))
    if meta.get("scenario_sha256"):
        print(f"\nscenario sha256 {meta['scenario_sha256']}, formation {meta.get('version', '?')}")
    if args.figures:
        from formation.sweep.figures import write_figures

        for path in write_figures(columns, args.figures, title=meta.get("scenario_name", "")):
            print(f"wrote {path}")
    return 0
