"""The body of ``formation trial`` (its parser: ``formation.commands.trial``)."""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

from formation.params import default_params
from formation.progress import status_line
from formation.trial import TRIAL_FLIGHT_TIME_S, fly_trial


def run(args: argparse.Namespace) -> int:
    if args.float64:
        jax.config.update("jax_enable_x64", True)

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
