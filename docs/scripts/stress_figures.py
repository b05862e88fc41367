"""Figures of the stress suite (docs/scenarios.md, stress section): success against
the swept condition, each with the bundled controllers as the files set them and
with the piece that matters for that condition turned off.

Each series is a 200-run ``formation sweep`` (seed 0) of a file under
``scenarios/stress/``, written to ``--results`` (a results file already there is
reused: delete it to fly again); the figures go to ``docs/figures/``:

* ``stress_success_vs_tilt.png``: ``formation_tilt_v1`` against table tilt, with
  and without integral action (``integral_rate_1_s = 0``);
* ``stress_success_vs_spin.png``: ``docking_spin_v1`` against the target's spin
  rate, with and without the port's rate feedforward (``feedforward_rate = 0``);
* ``stress_success_vs_noise.png``: ``formation_dropout_v1`` (60 % dropout)
  against the neighbour position noise, dispersed 0-5 cm (the velocity noise
  stays at the file's 5 cm/s), as the file flies it.

    python docs/scripts/stress_figures.py --results /tmp/stress-results

Run from the repository root (``python -m formation.cli`` of this checkout).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from formation.sweep.report_figures import resolve_condition, success_vs_figure
from formation.sweep.store import read_results

REPO = Path(__file__).resolve().parents[2]
STRESS = REPO / "scenarios" / "stress"
FIGURES = REPO / "docs" / "figures"
RUNS, SEED = 200, 0

#: figure -> (scenario, condition column, axis label, scale, [(label, results stem, --vary ...)]).
FIGURES_SPEC = {
    "stress_success_vs_tilt.png": (
        "formation_tilt_v1", "table.tilt_mrad", "table tilt, mrad", 1.0,
        [("integral action (file)", "tilt", []),
         ("no integral action", "tilt_noint", ["agents.*.controller.gains.integral_rate_1_s=0"])],
    ),
    "stress_success_vs_spin.png": (
        "docking_spin_v1", "agents.target.yaw_rate_deg_s", "target spin rate, deg/s", 1.0,
        [("port-rate feedforward (file)", "spin", []),
         ("absolute-rate loop", "spin_noff", ["agents.chaser.controller.gains.feedforward_rate=0"])],
    ),
    "stress_success_vs_noise.png": (
        "formation_dropout_v1", "sensing.neighbour_position_std_m", "neighbour position noise std, cm", 100.0,
        [("file's gains", "noise", ["sensing.neighbour_position_std_m=uniform(0.0,0.05)"])],
    ),
}


def sweep(scenario: str, out: Path, vary: list[str]) -> None:
    if out.exists():
        return
    cmd = [sys.executable, "-m", "formation.cli", "sweep", str(STRESS / f"{scenario}.toml"), "--runs", str(RUNS),
           "--seed", str(SEED), "--out", str(out), "--quiet"]
    for v in vary:
        cmd += ["--vary", v]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=REPO)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", type=Path, required=True, help="folder for the sweeps' results files")
    ap.add_argument("--out", type=Path, default=FIGURES)
    args = ap.parse_args()
    args.results.mkdir(parents=True, exist_ok=True)
    for name, (scenario, condition, xlabel, scale, series) in FIGURES_SPEC.items():
        drawn = []
        for label, stem, vary in series:
            path = args.results / f"{stem}.parquet"
            sweep(scenario, path, vary)
            cols, _ = read_results(path)
            col = resolve_condition(cols, condition)
            drawn.append((label, cols[col], cols["success"]))
        print("wrote", success_vs_figure(drawn, xlabel, args.out / name, title=scenario, scale=scale))


if __name__ == "__main__":
    main()
