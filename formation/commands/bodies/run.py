"""The body of ``formation run`` (its parser: ``formation.commands.run``).

With ``--rerun`` / ``--spawn`` the body is :mod:`formation.commands.bodies.run_record`,
which flies and prints with :func:`fly_and_print` and then records; so a run
that records nothing does not import rerun (about 0.45 s of CPU).
"""

from __future__ import annotations

import argparse
import math

import jax
import jax.numpy as jnp

from formation.progress import status_line
from formation.rollout import failure_name, run_keys, run_one
from formation.scenario import load
from formation.sweep.runner import param_column
from formation.tasks import FAILED, NOT_REACHED, SUCCEEDED


def run(args: argparse.Namespace) -> int:
    _, out = fly_and_print(args, record=False)
    return exit_status(out)


def exit_status(out) -> int:
    """0 when the mission succeeded, 1 when it failed (``docs/cli.md``)."""
    return 0 if bool(out["success"]) else 1


def fly_and_print(args: argparse.Namespace, *, record: bool):
    """Fly run ``args.run`` of ``args.seed`` (with its trajectory when ``record``)
    and print its outcome; returns ``(scenario, outputs)``."""
    if args.float64:
        jax.config.update("jax_enable_x64", True)

    scenario = load(args.scenario)
    key = run_keys(args.seed, args.run, 1)[0]
    with status_line(f"{scenario.name}: compiling and flying run {args.run} of seed {args.seed}"):
        out = run_one(scenario, key, record=record, dtype=jnp.float64 if args.float64 else jnp.float32)

    print(f"{scenario.name}: {scenario.description}")
    print(f"seed {args.seed}, run {args.run}: {'SUCCESS' if out['success'] else 'FAILURE'} at t = {float(out['end_time_s']):.1f} s")
    print()
    print(f"{'phase':<16} {'task':<12} {'outcome':<22} {'start s':>8} {'end s':>8} {'time s':>8}")
    for p, ph in enumerate(scenario.phases):
        status = int(out["phase_status"][p])
        if status == SUCCEEDED:
            outcome = "succeeded"
        elif status == FAILED:
            outcome = f"failed: {failure_name(out['phase_failure'][p])}"
        elif status == NOT_REACHED:
            outcome = "not reached"
        else:
            outcome = "active"
        cells = [_fmt(out["phase_start_s"][p]), _fmt(out["phase_end_s"][p]), _fmt(out["phase_time_s"][p])]
        print(f"{ph.name:<16} {ph.task:<12} {outcome:<22} {cells[0]:>8} {cells[1]:>8} {cells[2]:>8}")
    print()
    # contacts: contact events (touches begun); collisions and edge hits: impulses (docs/world.md).
    print(f"{'agent':<12} {'p0 bar':>8} {'p bar':>8} {'air kg':>8} {'contacts':>8} {'collisions':>10} {'edge hits':>9}  state")
    for i, name in enumerate(scenario.agent_names):
        state = "grounded" if out["grounded"][i] else ("lost" if out["lost"][i] else "flying")
        print(
            f"{name:<12} {float(out['initial_pressure_bar'][i]):8.1f} {float(out['final_pressure_bar'][i]):8.1f} "
            f"{float(out['air_used_kg'][i]):8.4f} {int(out['contact_event_count'][i]):8d} "
            f"{int(out['collision_count'][i]):10d} {int(out['edge_hit_count'][i]):9d}  {state}"
        )
    if args.dispersion:

        # Named as the sweep's param.* columns (agents and phases by name).
        disp = {param_column(scenario, k[len("dispersion/"):])[len("param."):]: float(v)
                for k, v in out.items() if k.startswith("dispersion/")}
        if disp:
            print()
            for k, v in disp.items():
                print(f"{k:<36} {v:12.5g}")
    return scenario, out


def _fmt(x) -> str:
    x = float(x)
    return "-" if math.isnan(x) else f"{x:.1f}"
