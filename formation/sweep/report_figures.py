"""Success against a swept condition (``formation report --vs NAME``), drawn with matplotlib.

Promises:

* :func:`resolve_condition` turns what a user types (``table.tilt_mrad``,
  ``param.table.tilt_mrad`` or a unique ending such as ``tilt_mrad``) into a
  dispersed ``param.*`` column, or raises ``ValueError`` listing the dispersed
  columns of the file.
* :func:`condition_rate` bins a condition into ``bins`` **equal-width** bins over
  its range (so the x axis reads as the condition, unlike the equal-count bins
  of ``sweep_success_vs_params.png``) and gives, per non-empty bin, the runs,
  the successes, the success fraction and its Wilson 95 % interval
  (:func:`formation.sweep.stats.wilson_interval`).
* :func:`success_vs_figure` draws one or more series (e.g. two results files,
  before and after a change) on one axis, with the runs per bin written at
  each point, into ``sweep_success_vs_<condition>.png``; :func:`write_condition_figures`
  does it for the named conditions of one results file.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from formation.sweep.figures import _save, dispersed_params
from formation.sweep.stats import wilson_interval

#: Default number of equal-width bins (200 runs: about 25 a bin, a Wilson half-width
#: of at most about 19 points at 50 %).
DEFAULT_BINS = 8


def resolve_condition(columns: dict[str, np.ndarray], name: str) -> str:
    """The dispersed ``param.*`` column ``name`` means (exact, with or without ``param.``, or a unique ending)."""
    params = dispersed_params(columns)
    for cand in (name, f"param.{name}"):
        if cand in params:
            return cand
    ends = [k for k in params if k.endswith("." + name)]
    if len(ends) == 1:
        return ends[0]
    known = ", ".join(k[len("param."):] for k in params) or "none"
    what = f"matches {len(ends)} columns" if ends else "is not a dispersed parameter of this file"
    raise ValueError(f"--vs {name!r} {what}; dispersed: {known}")


def condition_rate(x: np.ndarray, ok: np.ndarray, bins: int = DEFAULT_BINS, lo: float | None = None, hi: float | None = None):
    """Success per equal-width bin of ``x`` over ``[lo, hi]`` (default: its range).

    Returns:
        dict of arrays over the non-empty bins: ``centre``, ``n`` (runs), ``k``
        (successes), ``rate``, ``low``, ``high`` (Wilson 95 %), and ``edges`` (all ``bins + 1``).
    """
    x = np.asarray(x, np.float64)
    ok = np.asarray(ok, bool)
    keep = np.isfinite(x)
    x, ok = x[keep], ok[keep]
    lo = float(np.min(x)) if lo is None else lo
    hi = float(np.max(x)) if hi is None else hi
    edges = np.linspace(lo, hi, bins + 1)
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
    n = np.bincount(which, minlength=bins)
    k = np.bincount(which, weights=ok.astype(np.float64), minlength=bins).astype(int)
    full = n > 0
    ci = np.array([wilson_interval(int(a), int(b)) for a, b in zip(k[full], n[full])]).reshape(-1, 2)
    centre = 0.5 * (edges[:-1] + edges[1:])
    return {"centre": centre[full], "n": n[full], "k": k[full], "rate": k[full] / n[full],
            "low": ci[:, 0], "high": ci[:, 1], "edges": edges}


def slug(column: str) -> str:
    """File-name part of a column: ``param.table.tilt_mrad`` -> ``table_tilt_mrad``."""
    name = column[len("param."):] if column.startswith("param.") else column
    return re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_")


def success_vs_figure(series, xlabel: str, path: str | Path, title: str = "", bins: int = DEFAULT_BINS,
                      scale: float = 1.0) -> Path:
    """Draw ``series`` (``[(label, x, ok), ...]``) as success % against ``x * scale``, one line each.

    The bins are common to all series (the pooled range), so the points line up.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = np.concatenate([np.asarray(x, np.float64)[np.isfinite(x)] for _, x, _ in series]) * scale
    lo, hi = float(xs.min()), float(xs.max())
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    total = []
    for i, (label, x, ok) in enumerate(series):
        r = condition_rate(np.asarray(x, np.float64) * scale, ok, bins, lo, hi)
        shift = (i - (len(series) - 1) / 2) * 0.12 * (hi - lo) / bins  # side by side, not on top
        ax.errorbar(r["centre"] + shift, 100 * r["rate"],
                    yerr=[100 * np.maximum(r["rate"] - r["low"], 0), 100 * np.maximum(r["high"] - r["rate"], 0)],
                    fmt="o-", capsize=3, label=f"{label} ({int(np.sum(ok))}/{len(ok)})" if label else None)
        for cx, cy, n in zip(r["centre"] + shift, 100 * r["rate"], r["n"]):
            ax.annotate(str(n), (cx, cy), textcoords="offset points", xytext=(4, -10), fontsize=6, color="0.4")
        total.append(len(ok))
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success %")
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    if any(label for label, _, _ in series):
        ax.legend(fontsize=8, loc="lower left")
    runs = " + ".join(str(t) for t in total)
    ax.set_title(f"{title}: success vs {xlabel}\n({runs} runs, {bins} equal-width bins, Wilson 95 %, runs per bin in grey)", fontsize=9)
    fig.tight_layout()
    return _save(fig, Path(path))


def write_condition_figures(columns: dict[str, np.ndarray], names, out_dir: str | Path, title: str = "",
                            bins: int = DEFAULT_BINS) -> list[Path]:
    """``sweep_success_vs_<condition>.png`` in ``out_dir`` for each name (:func:`resolve_condition`)."""
    ok = np.asarray(columns["success"], bool)
    cols = [resolve_condition(columns, name) for name in names]  # every name checked before drawing
    out_dir = Path(out_dir)
    out_dir.mkdir(exist_ok=True)
    written = []
    for col in cols:
        written.append(success_vs_figure([("", columns[col], ok)], col[len("param."):], out_dir / f"sweep_success_vs_{slug(col)}.png", title, bins))
    return written
