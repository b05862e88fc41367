"""``formation fit LOG``: estimate slider parameters from a lab's flight log.

``formation fit --synthesize OUT.csv`` instead writes a synthetic log flown by
the simulator with perturbed hardware (and prints that hardware), for trying
the fit and for the docs (``docs/fit.md``).
"""

from __future__ import annotations

import argparse
import warnings

from formation.commands import args as args_
from formation.progress import status_line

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
    p.add_argument("--fit", default=DEFAULT_FIT, help=f"comma-separated parameters to estimate (default {DEFAULT_FIT}; known: "
                   "mass, inertia, com_offset, thrust_scale, misalignment, bearing_flow, exhaust_velocity)")  # fmt: skip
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
    p.set_defaults(func=run)


def _priors(specs):
    from formation.fit.solve import Prior

    out = []
    for spec in specs:
        name, sep, rest = spec.partition("=")
        mean, sep2, std = rest.partition(":")
        try:
            if not (sep and sep2):
                raise ValueError
            out.append(Prior(name.strip(), float(mean), float(std)))
        except ValueError:
            raise ValueError(f"--prior {spec!r}: expected NAME=MEAN:STD, e.g. mass=4.436:0.002") from None
    return tuple(out)


def run(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from formation.fit import PARAMETERS, read_log, report, solve, synthetic, write_log
    from formation.fit.model import NoiseModel
    from formation.params import default_params

    base = default_params(jnp.float64)
    if args.synthesize:
        if args.log:
            raise ValueError(f"give either LOG ({args.log}) or --synthesize, not both")
        steps = int(round(args.duration_s / base.timing.control_dt_s))
        truth = synthetic.perturbed(base, seed=args.seed)
        commands = synthetic.identification(base, steps, seed=args.seed)
        std = (args.position_std_m, args.yaw_std_rad, args.pressure_std_bar) if args.noise else (0.0, 0.0, 0.0)
        with status_line("compiling and flying the synthetic log"):
            log = synthetic.synthesize(truth, commands, position_std_m=std[0], yaw_std_rad=std[1], pressure_std_bar=std[2], seed=args.seed)
        path = write_log(log, args.synthesize)
        print(f"wrote {path}: {log.n_samples} samples over {log.t_s[-1]:.1f} s, noise {std[0]} m / {std[1]} rad / {std[2]} bar")
        print(f"hardware flown (seed {args.seed}): mass {float(truth.platform.mass_kg):.5g} kg, "
              f"inertia {float(truth.platform.inertia_kg_m2):.5g} kg m^2")  # fmt: skip
        print("thrust_scale " + " ".join(f"{v:.4f}" for v in np.asarray(truth.thrusters.thrust_scale)))
        return 0
    if not args.log:
        raise ValueError("give a LOG to fit (or --synthesize OUT.csv to make one)")
    names = tuple(n.strip() for n in args.fit.split(",") if n.strip())
    for n in names:
        if n not in PARAMETERS:
            raise ValueError(f"--fit {n!r}: unknown parameter (known: {', '.join(PARAMETERS)})")
    log = read_log(args.log)
    dt = float(np.median(np.diff(log.t_s)))
    priors = _priors(args.prior)
    with status_line(f"compiling and fitting {', '.join(names)}"):
        result = solve.fit(
            log,
            base,
            names,
            horizon=max(2, int(round(args.horizon_s / dt))),
            noise=NoiseModel(args.position_std_m, args.yaw_std_rad, args.pressure_std_bar),
            priors=priors,
        )
    print(f"{log.source}: {log.n_samples} samples over {log.t_s[-1] - log.t_s[0]:.1f} s, {log.n_thrusters} valves")
    print(report.table(result))
    if args.figure:
        print(f"wrote {report.residual_figure(result, args.figure, title=f'formation fit {log.source}')}")
    if args.out:
        path, left_out = report.write_scenario(result, args.scenario, args.out, agents=args.agent, log_name=log.source)
        print(f"wrote {path} (template {args.scenario})")
        for n in left_out:
            print(f"note: the scenario format has no field for {n}; it is in {path} as a comment only")
    if not result.converged:
        warnings.warn(f"the solver stopped after {result.steps} steps without meeting its tolerance; the estimates may be off")
    return 0
