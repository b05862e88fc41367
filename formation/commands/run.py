"""``formation run SCENARIO``: fly one run of a scenario and print its outcome.

Run ``I`` of seed ``S`` (``--seed S --run I``) is the same run as run ``I`` of
``formation sweep --seed S`` (key ``fold_in(PRNGKey(S), I)``).

Visualization hook: ``--rerun out.rrd`` / ``--spawn`` record the run with
``formation.viz.record_rollout`` when that module is installed; otherwise
the command fails with "visualization not installed".
"""

from __future__ import annotations

import argparse
import importlib.util
import math

from pathlib import Path

from formation.commands import args as args_
from formation.progress import status_line


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run",
        help="fly one run of a scenario; print phase outcomes, time, air per agent, collisions",
        description="Fly run I of seed S of a scenario (the same run as row I of a sweep with seed S) "
        "and print each phase's outcome and each agent's air, collisions and state. "
        "Exit status 0 when the mission succeeded, 1 when it failed, 2 for a user error.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="a scenario file (TOML) or a bundled name, e.g. docking_v1")
    p.add_argument("--seed", type=args_.seed, default=0, help="seed of the run keys, in [0, 2**32) (default 0)")
    p.add_argument("--run", type=args_.nonnegative_int, default=0, help="run index under the seed, as in a sweep (default 0)")
    p.add_argument("--float64", action="store_true", help="fly in float64 instead of float32")
    p.add_argument("--dispersion", action="store_true", help="also print the dispersed values drawn for the run")
    p.add_argument("--rerun", metavar="OUT.rrd", type=args_.output_file, default=None, help="record the run to a rerun file")
    p.add_argument("--spawn", action="store_true",
                   help="stream the run to a new rerun viewer (without a display: a warning, and the recording "
                   "goes to --rerun or SCENARIO.seedS.runI.rrd)")
    p.set_defaults(func=run)


def _viz_available() -> bool:
    try:
        return importlib.util.find_spec("formation.viz") is not None
    except ModuleNotFoundError:
        return False


def run(args: argparse.Namespace) -> int:
    import jax

    if args.float64:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from formation.rollout import failure_name, run_keys, run_one
    from formation.scenario import load
    from formation.tasks import FAILED, NOT_REACHED, SUCCEEDED

    record = bool(args.rerun or args.spawn)
    if record and not _viz_available():
        raise ValueError("visualization not installed (formation.viz is missing): drop --rerun/--spawn")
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
    print(f"{'agent':<12} {'p0 bar':>8} {'p bar':>8} {'air kg':>8} {'collisions':>10} {'edge hits':>9}  state")
    for i, name in enumerate(scenario.agent_names):
        state = "grounded" if out["grounded"][i] else ("lost" if out["lost"][i] else "flying")
        print(
            f"{name:<12} {float(out['initial_pressure_bar'][i]):8.1f} {float(out['final_pressure_bar'][i]):8.1f} "
            f"{float(out['air_used_kg'][i]):8.4f} {int(out['collision_count'][i]):10d} {int(out['edge_hit_count'][i]):9d}  {state}"
        )
    if args.dispersion:
        from formation.sweep.runner import param_column

        # Named as the sweep's param.* columns (agents and phases by name).
        disp = {param_column(scenario, k[len("dispersion/"):])[len("param."):]: float(v)
                for k, v in out.items() if k.startswith("dispersion/")}
        if disp:
            print()
            for k, v in disp.items():
                print(f"{k:<36} {v:12.5g}")
    if record:
        from formation.viz import record_rollout
        from formation.viz.recorder import display_available
        from formation.viz.runs import run_recording_id

        path = args.rerun
        if args.spawn and path is None and not display_available():
            path = Path(f"{scenario.name}.seed{args.seed}.run{args.run}.rrd")  # keep what --spawn would show
        with status_line(f"writing the recording of run {args.run}"):
            path = record_rollout(out, scenario, path=path, spawn=args.spawn,
                                  recording_id=run_recording_id(scenario.name, args.seed, args.run))
        if path is not None:
            print(f"\nrecorded to {path}")
    return 0 if bool(out["success"]) else 1


def _fmt(x) -> str:
    x = float(x)
    return "-" if math.isnan(x) else f"{x:.1f}"
