"""The body of ``formation openloop`` (its parser: ``formation.commands.openloop``)."""

from __future__ import annotations

import argparse

import jax

from formation.openloop import DURATION_S, run_study
from formation.progress import status_line


def run(args: argparse.Namespace) -> int:
    jax.config.update("jax_enable_x64", True)

    with status_line("compiling and flying the open-loop study"):
        o = run_study()
    print(f"two-step ramp on f_x, f_y, tau over {DURATION_S:.0f} s (docs/openloop.md)")
    print(f"final pose ideal     x={o['ideal'][-1, 0]:7.3f} m  y={o['ideal'][-1, 1]:7.3f} m  theta={o['ideal'][-1, 2]:7.3f} rad")
    print(f"final pose thrusters x={o['actuated'][-1, 0]:7.3f} m  y={o['actuated'][-1, 1]:7.3f} m  theta={o['actuated'][-1, 2]:7.3f} rad")
    print(f"largest position difference {o['max_position_error_m']:.3f} m, heading {o['max_heading_error_rad']:.3f} rad")
    return 0
