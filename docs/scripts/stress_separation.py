"""Minimum separation and contacts of a multi-slider scenario, with a controller gain set or not.

Flies ``--runs`` runs (the sweep's keys: run ``i`` of ``--seed``) with trajectories
recorded and prints the success rate, the runs with a slider-slider contact and the
smallest centre-to-centre distance per run (quantiles), as in the stress section of
``docs/scenarios.md``. ``--gain NAME=VALUE`` sets a gain of every agent's controller
(e.g. ``--gain cbf=0`` to fly the CBF-filtered file without the filter).

    python docs/scripts/stress_separation.py scenarios/stress/rendezvous_eight_v1.toml --runs 200
    python docs/scripts/stress_separation.py scenarios/stress/rendezvous_eight_v1.toml --runs 200 --gain cbf=0
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import numpy as np

from formation.params import PAPER_DIAMETER_M
from formation.rollout import run_batch, run_keys
from formation.scenario import from_dict


def with_gain(raw: dict, name: str, value: float) -> dict:
    """``raw`` with gain ``name`` set on every agent's controller."""
    for agent in raw["agents"]:
        c = agent.get("controller", "idle")
        c = {"policy": c} if isinstance(c, str) else dict(c)
        c["gains"] = {**c.get("gains", {}), name: value}
        agent["controller"] = c
    return raw


def min_separation_m(states) -> np.ndarray:
    """``(R,)`` smallest centre distance over the run and all pairs, from ``(R, T, A, 6)`` states."""
    p = states[..., :2]
    d = np.linalg.norm(p[:, :, :, None, :] - p[:, :, None, :, :], axis=-1)
    a = d.shape[-1]
    d[..., np.arange(a), np.arange(a)] = np.inf
    return d.min(axis=(1, 2, 3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    raw = tomllib.loads(args.scenario.read_text(encoding="utf-8"))
    for item in args.gain:
        name, value = item.split("=", 1)
        raw = with_gain(raw, name, float(value))
    scenario = from_dict(raw, source=str(args.scenario))
    out = run_batch(scenario, run_keys(args.seed, 0, args.runs), record=True)
    sep = min_separation_m(out["traj/state"])
    touched = out["traj/collided_with"].any(axis=(1, 2, 3))
    q = np.percentile(sep, [0, 5, 50, 95])
    print(f"{args.scenario.name} {' '.join(args.gain)}: {args.runs} runs, seed {args.seed}")
    print(f"success {out['success'].mean() * 100:.1f} %; runs with contact {touched.sum()}; "
          f"runs closer than {PAPER_DIAMETER_M} m {np.sum(sep < PAPER_DIAMETER_M)}")
    print(f"min separation, m: min {q[0]:.3f}  p5 {q[1]:.3f}  p50 {q[2]:.3f}  p95 {q[3]:.3f}")


if __name__ == "__main__":
    main()
