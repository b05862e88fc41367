"""``formation trial``: fly the paper's initial trial (no scenario file needed)."""

from __future__ import annotations

from formation.commands import args as args_
from formation.commands import deferred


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
    p.set_defaults(func=deferred("trial"))
