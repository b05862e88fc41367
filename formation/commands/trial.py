"""``formation trial``: fly the paper's initial trial (no scenario file needed)."""

from __future__ import annotations

import argparse

from formation.commands import args as args_
from formation.progress import status_line


def add_parser(sub) -> None:
    p = sub.add_parser(
        "trial",
        help="reproduce the paper's initial trial (200 bar, RC, ~7 min)",
        description="Fly the paper's initial trial: one Slider from a full tank, thrusters open about "
        "30 % of the time, until the air bearings ground it; print the flight time (the paper: about "
        "7 minutes), the mean open valves and the air used (docs/air.md).",
    )
    p.add_argument("--pressure-bar", type=args_.positive_float, default=201.01325,
                   help="initial tank pressure, bar absolute, at most the 300 bar rating "
                   "(default 201.01325: the paper's 200 bar gauge)")
    p.add_argument("--float64", action="store_true", help="fly in float64 instead of float32")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import jax

    if args.float64:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from formation.params import default_params
    from formation.trial import TRIAL_FLIGHT_TIME_S, fly_trial

    if not 0.0 < args.pressure_bar <= 300.0:
        raise ValueError(f"--pressure-bar = {args.pressure_bar}: must be in (0, 300] (the tank's rating)")
    with status_line("compiling and flying the trial"):
        out = fly_trial(default_params(jnp.float64 if args.float64 else jnp.float32), args.pressure_bar, max_time_s=900.0)
    t = out["flight_time_s"]
    flown = out["time_s"] <= t
    print(f"initial tank pressure   {args.pressure_bar:8.1f} bar")
    print(f"flight time             {t:8.1f} s   (paper: about {TRIAL_FLIGHT_TIME_S:.0f} s)")
    print(f"mean open valves        {out['open_valves'][flown].mean():8.3f}     (paper: 30 % on-time)")
    print(f"air used                {out['air_used_kg'][flown][-1] * 1000:8.1f} g")
    return 0
