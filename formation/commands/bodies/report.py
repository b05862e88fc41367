"""The body of ``formation report`` (its parser: ``formation.commands.report``)."""

from __future__ import annotations

from formation.sweep.core import title_for
from formation.sweep.figures import write_figures
from formation.sweep.report_figures import resolve_condition, write_condition_figures
from formation.sweep.stats import format_summary, summarize
from formation.sweep.store import SUMMARY_COLUMNS, read_results


def run(args) -> int:
    if args.vs and not args.figures:
        raise ValueError("--vs draws a figure: give --figures DIR too")
    columns, meta = read_results(args.results, required=SUMMARY_COLUMNS)
    for name in args.vs:
        resolve_condition(columns, name)  # a bad name fails before anything is drawn
    print(format_summary(summarize(columns, title_for(meta))))
    if meta.get("scenario_sha256"):
        print(f"\nscenario sha256 {meta['scenario_sha256']}, formation {meta.get('version', '?')}")
    if args.figures:
        for path in write_figures(columns, args.figures, title=meta.get("scenario_name", "")):
            print(f"wrote {path}")
        for path in write_condition_figures(columns, args.vs, args.figures, title=meta.get("scenario_name", ""), bins=args.bins):
            print(f"wrote {path}")
    return 0
