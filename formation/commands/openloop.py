"""``formation openloop``: the paper's open-loop ramp study (ideal vs thrusters)."""

from __future__ import annotations

from formation.commands import deferred


def add_parser(sub) -> None:
    p = sub.add_parser(
        "openloop",
        help="the paper's open-loop ramp: ideal vs thruster-actuated response",
        description="Fly the paper's open-loop study: a two-step ramp on f_x, f_y and tau, once with the "
        "ideal wrench and once through allocation, PWM and the thrusters, in float64; print both final "
        "poses and their largest difference (docs/openloop.md).",
    )
    p.set_defaults(func=deferred("openloop"))
