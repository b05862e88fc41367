"""The body of ``formation fit`` (its parser: ``formation.commands.fit``)."""

from __future__ import annotations

import argparse
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from formation.commands.fit import fit_names
from formation.fit import read_log, report, solve, synthetic, write_log
from formation.fit.model import NoiseModel
from formation.fit.solve import Prior
from formation.params import default_params
from formation.progress import status_line


def _priors(specs):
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
    # formation.commands.fit.check has checked LOG / --synthesize, the --fit
    # names and the --scenario template before JAX was imported.
    jax.config.update("jax_enable_x64", True)

    base = default_params(jnp.float64)
    if args.synthesize:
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
    names = fit_names(args.fit)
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
