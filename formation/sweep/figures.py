"""Figures of a sweep (``formation report --figures DIR``), drawn with matplotlib.

* ``sweep_success_vs_params.png``: for the dispersed parameters (``param.*``
  columns that are not constant), the success rate in ten equal-count bins of
  the parameter, with Wilson 95 % intervals; the ``max_panels`` parameters
  whose bins differ most (chi-square of the bins' success counts) come first,
  the others are named in the figure's footnote.
* ``sweep_time_to_success.png``: histogram of the time to success.
* ``sweep_air_used.png``: histogram of the air used, one series per agent.
"""

from __future__ import annotations

import math
import os
import re
import textwrap
from pathlib import Path

import numpy as np

from formation.sweep.stats import wilson_interval


def dispersed_params(columns: dict[str, np.ndarray]) -> list[str]:
    """``param.*`` columns whose values vary across runs."""
    out = []
    for k, v in columns.items():
        if k.startswith("param.") and np.issubdtype(np.asarray(v).dtype, np.number):
            v = np.asarray(v, dtype=np.float64)
            if np.isfinite(v).any() and np.nanmax(v) > np.nanmin(v):
                out.append(k)
    return out


def binned_rate(x: np.ndarray, ok: np.ndarray, bins: int = 10):
    """Success rate in equal-count bins of ``x``: ``(centre, rate, low, high)`` arrays."""
    order = np.argsort(x, kind="stable")
    groups = [g for g in np.array_split(order, min(bins, len(x))) if g.size]
    centre = np.array([x[g].mean() for g in groups])
    k = np.array([int(ok[g].sum()) for g in groups])
    n = np.array([g.size for g in groups])
    ci = np.array([wilson_interval(int(a), int(b)) for a, b in zip(k, n)])
    return centre, k / n, ci[:, 0], ci[:, 1]


def bin_chi2(x: np.ndarray, ok: np.ndarray, bins: int = 10) -> float:
    """Chi-square of the success counts in equal-count bins of ``x`` against one common rate."""
    order = np.argsort(x, kind="stable")
    groups = [g for g in np.array_split(order, min(bins, len(x))) if g.size]
    p = ok.mean()
    if p in (0.0, 1.0):
        return 0.0
    return float(sum((ok[g].sum() - g.size * p) ** 2 / (g.size * p * (1 - p)) for g in groups))


def _label(name: str, agents: list[str]) -> str:
    """``param.agents.chaser.mass_kg`` -> ``chaser.mass_kg`` (files before the
    agent-name rule said ``param.agents[0].mass_kg``: mapped by the air columns)."""
    name = name[len("param."):]
    if name.startswith("agents.") and name.split(".")[1] in agents:
        return name[len("agents."):]
    m = re.match(r"^agents\[(\d+)\]\.(.*)$", name)
    if m and int(m.group(1)) < len(agents):
        return f"{agents[int(m.group(1))]}.{m.group(2)}"
    return name


def write_figures(columns: dict[str, np.ndarray], out_dir: str | os.PathLike, title: str = "",
                  max_panels: int = 9) -> list[Path]:
    """Draw the report's figures into ``out_dir`` (created if needed).

    Args:
        columns: a results file's columns (:func:`formation.sweep.store.read_results`).
        out_dir: directory for the PNG files.
        title: prefix of the figure titles (the scenario name).
        max_panels: most parameters drawn in the success figure.

    Returns:
        The paths written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(exist_ok=True)  # its parent must exist (no silent tree)
    ok = np.asarray(columns["success"], dtype=bool)
    written = []
    agents = [k[len("air_used_kg."):] for k in columns if k.startswith("air_used_kg.")]
    params = dispersed_params(columns)
    params.sort(key=lambda k: -bin_chi2(np.asarray(columns[k], np.float64), ok))
    rest, params = params[max_panels:], params[:max_panels]
    if params:
        ncols = min(3, len(params))
        nrows = math.ceil(len(params) / ncols)
        fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.2 * nrows), squeeze=False)
        for ax, name in zip(axes.flat, params):
            x = np.asarray(columns[name], dtype=np.float64)
            centre, rate, low, high = binned_rate(x, ok)
            ax.errorbar(centre, 100 * rate, yerr=[100 * np.maximum(rate - low, 0), 100 * np.maximum(high - rate, 0)], fmt="o-", capsize=3)
            ax.set_xlabel(_label(name, agents))
            ax.set_ylabel("success %")
            ax.set_ylim(-3, 103)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(params):]:
            ax.axis("off")
        fig.suptitle(f"{title}: success vs dispersed parameters\n({ok.size} runs, 10 equal-count bins, Wilson 95%)")
        if rest:
            names = ", ".join(_label(k, agents) for k in rest)
            fig.text(0.01, 0.005, "\n".join(textwrap.wrap(f"not shown (bins differ less): {names}", 40 * ncols)),
                     fontsize=7, va="bottom")
        fig.tight_layout(rect=(0, 0.07 if rest else 0, 1, 1))
        written.append(_save(fig, out_dir / "sweep_success_vs_params.png"))
    t = np.asarray(columns.get("time_to_success_s", []), dtype=np.float64)
    t = t[np.isfinite(t)]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    if t.size:
        ax.hist(t, bins=40)
    ax.set_xlabel("time to success [s]")
    ax.set_ylabel("runs")
    ax.set_title(f"{title}: time to success ({t.size} of {ok.size} runs succeeded)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    written.append(_save(fig, out_dir / "sweep_time_to_success.png"))
    air = [k for k in columns if k.startswith("air_used_kg.")]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for k in air:
        v = np.asarray(columns[k], dtype=np.float64)
        ax.hist(v[np.isfinite(v)], bins=40, alpha=0.6, label=k[len("air_used_kg."):])
    if air:
        ax.legend()
    ax.set_xlabel("air used [kg]")
    ax.set_ylabel("runs")
    ax.set_title(f"{title}: air used per agent")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    written.append(_save(fig, out_dir / "sweep_air_used.png"))
    return written


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    # Drawn under a temporary name and moved into place: never a half PNG.
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if tmp.exists():
            tmp.unlink()
    return path
