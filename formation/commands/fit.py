"""``formation fit LOG``: estimate slider parameters from a lab's flight log.

``formation fit --synthesize OUT.csv`` instead writes a synthetic log flown by
the simulator with perturbed hardware (and prints that hardware), for trying
the fit and for the docs (``docs/fit.md``).
"""

from __future__ import annotations

from formation.commands import args as args_
from formation.commands import deferred
from formation.inputs import PARAMETERS, resolve

DEFAULT_FIT = "mass,inertia,thrust_scale"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "fit",
        help="estimate mass, inertia, thrust scales... from a flight log (docs/fit.md)",
        description="Estimate slider parameters from a motion-capture flight log (CSV or Parquet, layout in "
        "docs/fit.md) by Levenberg-Marquardt least squares over short prediction segments; print the "
        "estimates with 1-sigma uncertainties, optionally write the residual figure and a scenario file "
        "with the fitted slider. --synthesize writes a log flown by the simulator instead.",
    )
    p.add_argument("log", metavar="LOG", nargs="?", help="flight log, .csv or .parquet (layout: docs/fit.md)")
    p.add_argument("--fit", default=DEFAULT_FIT, help=f"comma-separated parameters to estimate (default {DEFAULT_FIT}; known: {', '.join(PARAMETERS)})")
    p.add_argument("--prior", action="append", default=[], metavar="NAME=MEAN:STD",
                   help="Gaussian prior on a fitted parameter, e.g. mass=4.436:0.002 (a weighed mass); repeatable")  # fmt: skip
    p.add_argument("--horizon-s", type=args_.positive_float, default=4.0, help="length of each prediction segment, s (default 4)")
    p.add_argument("--position-std-m", type=args_.positive_float, default=0.005, help="position noise the residuals are weighted by (default 0.005)")
    p.add_argument("--yaw-std-rad", type=args_.positive_float, default=0.01, help="yaw noise the residuals are weighted by (default 0.01)")
    p.add_argument("--pressure-std-bar", type=args_.positive_float, default=1.0, help="tank-pressure noise, for fitting air parameters (default 1)")
    p.add_argument("--scenario", default="goto_v1", help="template scenario the fitted slider is written into (default goto_v1)")
    p.add_argument("--agent", action="append", default=None, help="agent of the template that gets the fit (default: all); repeatable")
    p.add_argument("--out", type=args_.output_file, default=None, metavar="OUT.toml", help="write the scenario with the fitted slider here")
    p.add_argument("--figure", type=args_.output_file, default=None, metavar="OUT.png", help="write the residual figure here")
    g = p.add_argument_group("synthetic logs")
    g.add_argument("--synthesize", type=args_.output_file, default=None, metavar="OUT.csv", help="write a synthetic log (.csv or .parquet) instead of fitting")
    g.add_argument("--duration-s", type=args_.positive_float, default=28.0, help="length of the synthetic flight, s (default 28)")
    g.add_argument("--seed", type=args_.seed, default=0, help="seed of the perturbed hardware, manoeuvre and noise (default 0)")
    g.add_argument("--noise", action="store_true", help="add measurement noise of --position-std-m and --yaw-std-rad")
    p.set_defaults(func=deferred("fit", check))


def fit_names(text: str) -> tuple[str, ...]:
    """The parameters ``--fit`` names, each one of :data:`formation.inputs.PARAMETERS`.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    for n in names:
        if n not in PARAMETERS:
            raise ValueError(f"--fit {n!r}: unknown parameter (known: {', '.join(PARAMETERS)})")
    return names


def check(args) -> None:
    """Before JAX: LOG or ``--synthesize`` (one of them), the ``--fit`` names, and
    the ``--scenario`` template when ``--out`` will be written from it."""
    if args.synthesize:
        if args.log:
            raise ValueError(f"give either LOG ({args.log}) or --synthesize, not both")
        return
    if not args.log:
        raise ValueError("give a LOG to fit (or --synthesize OUT.csv to make one)")
    fit_names(args.fit)
    if args.out:
        resolve(args.scenario)
