"""Fly a trained actor as every agent's controller over dispersed runs of its
scenario, beside the scenario's classical controllers on the same runs, with
the whole-episode runner (``formation.rollout.run_batch``: the way scenarios
and sweeps fly it).

    python policies/evaluate_trained.py rendezvous_v1                  # policies/trained/rendezvous_v1_wrench.npz, 200 runs
    python policies/evaluate_trained.py docking_v1 --path my.npz --runs 50

Prints and writes (``policies/trained/<scenario>_wrench_eval.json``) per
controller: success rate, median air per agent (g), mean and median contact
events per run (touches begun, per pair; the sweep's ``contact_events``
column) and edge events per run (``edge_events``), and the targets of issue 12 (success >= 95 %, median air
<= 2x classical, contacts <= classical) met or not.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from formation.cache import enable_compilation_cache
from formation.rollout import run_batch, run_keys
from formation.scenario import from_dict, load, resolve

ROOT = Path(__file__).resolve().parents[1]
#: Targets of issue 12 for a shipped trained policy.
SUCCESS_TARGET, AIR_RATIO_TARGET = 0.95, 2.0


def with_trained(scenario: str, path: str):
    """The scenario with every agent flying the ``trained`` policy from ``path``."""
    raw = tomllib.loads(resolve(scenario).read_text(encoding="utf-8"))
    for agent in raw["agents"]:
        agent["controller"] = {"policy": "trained", "gains": {"path": str(path)}}
    base, _, version = raw["name"].rpartition("_v")
    raw["name"] = f"{base}_trained_v{version}"  # a versioned name of its own
    return from_dict(raw, source=f"{scenario} flown by {path}")


def figures(out: dict) -> dict:
    coll = np.triu(np.asarray(out["pair_contact_events"]), 1).sum(axis=(1, 2))  # the sweep's contact_events
    edge = np.asarray(out["edge_event_count"]).sum(axis=1)  # the sweep's edge_events
    return {
        "runs": int(len(coll)),
        "success": float(np.mean(out["success"])),
        "median_air_g_per_agent": float(np.median(1000.0 * np.asarray(out["air_used_kg"]))),
        "mean_air_g_per_agent": float(np.mean(1000.0 * np.asarray(out["air_used_kg"]))),
        "mean_contacts_per_run": float(np.mean(coll)),
        "median_contacts_per_run": float(np.median(coll)),
        "mean_edge_events_per_run": float(np.mean(edge)),
        "mean_peak_impact_m_s": float(np.mean(np.asarray(out["peak_impact_m_s"]).max(axis=(1, 2)))),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario")
    p.add_argument("--path", default=None, help="the actor .npz (default policies/trained/<scenario>_wrench.npz)")
    p.add_argument("--runs", type=int, default=200)
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    enable_compilation_cache()  # the classical flight's program is the same for every actor: compiled once
    path = Path(args.path) if args.path else ROOT / "policies" / "trained" / f"{args.scenario}_wrench.npz"
    keys = run_keys(args.seed, 0, args.runs)
    res = {}
    for name, scenario in (("classical", resolve(args.scenario)), ("trained", with_trained(args.scenario, path))):
        t0 = time.perf_counter()
        sc = load(scenario) if isinstance(scenario, Path) else scenario
        res[name] = figures(run_batch(sc, keys))
        print(f"{name:9s} " + "  ".join(f"{k} {v:.3g}" for k, v in res[name].items()) + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
    c, t = res["classical"], res["trained"]
    res["targets"] = {
        "success_ge_95pct": t["success"] >= SUCCESS_TARGET,
        "median_air_le_2x_classical": t["median_air_g_per_agent"] <= AIR_RATIO_TARGET * c["median_air_g_per_agent"],
        "contacts_le_classical": t["mean_contacts_per_run"] <= c["mean_contacts_per_run"],
    }
    res["actor"] = str(path.name)
    print(json.dumps(res["targets"]))
    out = Path(args.out) if args.out else path.with_name(path.stem + "_eval.json")
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
