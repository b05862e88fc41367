"""``formation run SCENARIO``: fly one run of a scenario and print its outcome.

Run ``I`` of seed ``S`` (``--seed S --run I``) is the same run as run ``I`` of
``formation sweep --seed S`` (key ``fold_in(PRNGKey(S), I)``).

Visualization hook: ``--rerun out.rrd`` / ``--spawn`` record the run with
``formation.viz.record_rollout`` when that module is installed; otherwise
the command fails with "visualization not installed".
"""

from __future__ import annotations

from formation.commands import args as args_
from formation.commands import deferred
from formation.inputs import resolve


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
    p.set_defaults(func=deferred("run", check, body=lambda a: "run_record" if a.rerun or a.spawn else "run"))


def check(args) -> None:
    """Before JAX: the scenario is a file or a bundled name (the body's ``load`` resolves it the same way)."""
    resolve(args.scenario)
