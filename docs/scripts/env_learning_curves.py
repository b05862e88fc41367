"""Figures ``docs/figures/env_learning_<scenario>.png``: the learning curves of
the shipped trained policies (return against environment steps, with the
classical controller's and the random policy's lines), and below each the
air used per agent with the target (twice the classical controller's median).

Reads the histories ``policies/train_ippo.py`` writes beside each actor
(``policies/trained/<scenario>_wrench_history.npz``).

    python docs/scripts/env_learning_curves.py [scenario ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from formation.controllers import weights  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ("rendezvous_v1", "docking_v1", "formation_v1")


def figure(scenario: str) -> Path:
    h = np.load(ROOT / "policies" / "trained" / f"{scenario}_wrench_history.npz")
    steps = h["env_steps"] / 1e3
    ret, air = h["episode_return"], h["air_used_g"]
    ok = np.isfinite(ret)
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(6.4, 5.4), dpi=120, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    ax.plot(steps[ok], ret[ok], "-", lw=1, label="PPO, training episodes (stochastic)")
    lines = [("eval_trained_return", "tab:green", "trained, greedy"), ("eval_classical_return", "tab:blue", "classical controller"),
             ("eval_random_return", "tab:red", "random policy")]
    for key, color, name in lines:
        if key in h:
            v = float(np.mean(h[key]))
            ax.axhline(v, color=color, ls="--", label=f"{name}: {v:.0f}")
    for i, x in enumerate(np.asarray(h["stage_env_steps"])[1:] / 1e3 if "stage_env_steps" in h else []):
        for axis in (ax, bx):  # a run that started from an earlier stage's actor (--init-actor)
            axis.axvline(x, color="k", lw=0.8, alpha=0.5, label="new stage (other prices)" if i == 0 and axis is ax else None)
    ax.set_ylabel("episode return (per agent)")
    ax.set_yscale("symlog", linthresh=10.0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)

    _, meta = weights.read(ROOT / "policies" / "trained" / f"{scenario}_wrench.npz")
    ax.set_title(f"{scenario}: {meta.get('trainer', 'PPO')} from a cloned start", fontsize=10)
    bx.plot(steps[ok], air[ok], "-", lw=1, color="tab:gray", label="training episodes")
    for key, color, name in [("eval_trained_air_used_g", "tab:green", "trained"), ("eval_classical_air_used_g", "tab:blue", "classical")]:
        if key in h:
            bx.axhline(float(np.median(h[key])), color=color, ls="--", label=f"{name} (median): {np.median(h[key]):.1f} g")
    if "eval_classical_air_used_g" in h:  # issue 12's target for a shipped policy: at most twice the classical air
        target = 2.0 * float(np.median(h["eval_classical_air_used_g"]))
        bx.axhline(target, color="k", lw=0.8, ls=":", label=f"target, 2x classical: {target:.1f} g")
    bx.set_ylabel("air per agent, g")
    bx.set_xlabel("environment steps (thousands; 0.5 s each)")
    bx.grid(alpha=0.3)
    bx.legend(loc="upper right", fontsize=8)

    fig.tight_layout()
    out = ROOT / "docs" / "figures" / f"env_learning_{scenario}.png"
    fig.savefig(out)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    for s in p.parse_args(argv).scenarios:
        print(f"wrote {figure(s)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
