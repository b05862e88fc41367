"""What a fit says: a table of estimates, a residual figure, a scenario file.

Promises:

* :func:`table` is the estimates with their 1-sigma uncertainties, one line
  per element, in the parameters' units (``truth`` adds a column).
* :func:`residual_figure` writes the fit residuals against time (matplotlib PNG).
* :func:`write_scenario` writes the fitted slider into a scenario file that
  ``formation run`` and ``formation sweep`` take: a copy of a template
  scenario whose agents get the fitted ``mass_kg``, ``inertia_kg_m2``,
  ``thrust_scale``, ``misalignment_deg``, ``com_offset_mm``,
  ``bearing_flow_kg_s`` and ``exhaust_velocity_m_s`` (the scenario fields of
  ``docs/scenarios.md``). A fitted parameter the scenario format has no field
  for would be written as a comment and reported (none is, today).
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from formation.fit.parameters import get, lookup
from formation.fit.solve import FitResult
from formation.scenario import load
from formation.scenario.loader import resolve

#: Fitted parameter -> (agent field of a scenario file, factor from SI to the file's unit).
SCENARIO_FIELDS = {
    "mass": ("mass_kg", 1.0),
    "inertia": ("inertia_kg_m2", 1.0),
    "thrust_scale": ("thrust_scale", 1.0),
    "misalignment": ("misalignment_deg", 180.0 / math.pi),
    "com_offset": ("com_offset_mm", 1000.0),
    "bearing_flow": ("bearing_flow_kg_s", 1.0),
    "exhaust_velocity": ("exhaust_velocity_m_s", 1.0),
}


def _elements(result: FitResult, name: str):
    est = np.atleast_1d(result.estimate[name])
    std = np.atleast_1d(result.std[name])
    p = lookup(name)
    for k in range(est.size):
        label = name if np.ndim(result.estimate[name]) == 0 else f"{name}[{k + 1 if p.per_thruster else k}]"
        yield label, k, float(est[k]), float(std[k])


def table(result: FitResult, truth=None) -> str:
    """The estimates as text (``truth``: a ``SliderParams`` to compare with)."""
    head = f"{'parameter':<18} {'start':>11} {'estimate':>11} {'1-sigma':>10}"
    if truth is not None:
        head += f" {'truth':>11} {'error/sigma':>11}"
    lines = [head + "  unit"]
    for name in result.names:
        start = np.atleast_1d(result.initial[name])
        tv = None if truth is None else np.atleast_1d(np.asarray(get(truth, name)))
        for label, k, est, std in _elements(result, name):
            line = f"{label:<18} {start[k]:11.5g} {est:11.5g} {std:10.3g}"
            if tv is not None:
                z = (est - tv[k]) / std if std > 0 else float("nan")
                line += f" {tv[k]:11.5g} {z:11.2f}"
            lines.append(line + f"  {lookup(name).unit}")
    rms = result.rms
    lines.append("")
    lines.append(
        f"{result.n_segments} segments of {result.horizon} samples; {result.steps} Levenberg-Marquardt steps"
        f" ({'converged' if result.converged else 'NOT converged'}); residual variance {result.residual_variance:.3g}"
    )
    lines.append(f"RMS residual: x {rms[0] * 1e3:.2f} mm, y {rms[1] * 1e3:.2f} mm, yaw {rms[2] * 1e3:.2f} mrad")
    return "\n".join(lines)


def residual_figure(result: FitResult, path: str | Path, *, title: str = "") -> Path:
    """Residuals (prediction minus measurement) of x, y and yaw against time, PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    labels = [("x", 1e3, "mm"), ("y", 1e3, "mm"), ("yaw", 1e3, "mrad")]
    for ax, (name, f, unit), k in zip(axes, labels, range(3)):
        ax.plot(result.t_s, result.residual[:, k] * f, ".", ms=1.5)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{name} residual, {unit}")
        ax.text(0.01, 0.9, f"RMS {result.rms[k] * f:.2f} {unit}", transform=ax.transAxes, va="top")
    axes[-1].set_xlabel("time, s (each segment is predicted from its own fitted start)")
    fig.suptitle(title or "formation fit: prediction minus measurement")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_scenario(result: FitResult, template: str | Path, path: str | Path, *, agents=None, log_name: str = "") -> tuple[Path, list[str]]:
    """Write the template scenario with the fitted slider in it.

    Args:
        result: the fit.
        template: a scenario file or bundled name (``formation.scenario.resolve``).
        path: where to write (``.toml``).
        agents: names of the agents that get the fitted values (default: all).
        log_name: the log's file name, for the header comment.

    Returns:
        The path written, and the fitted parameters that have no scenario
        field (written as comments only).

    Raises:
        ValueError: an agent name the template does not have, or a result
            the loader rejects (checked by loading what was written).
    """
    src = resolve(template)
    raw = tomllib.loads(src.read_text(encoding="utf-8"))
    names = [a["name"] for a in raw.get("agents", [])]
    chosen = names if agents is None else list(agents)
    for a in chosen:
        if a not in names:
            raise ValueError(f"--agent {a!r}: not an agent of {src} (agents: {', '.join(names)})")
    left_out = [n for n in result.names if n not in SCENARIO_FIELDS]
    if isinstance(raw.get("name"), str):
        raw["name"] = re.sub(r"_v([0-9]+)$", r"_fit_v\1", raw["name"])
    for agent in raw["agents"]:
        if agent["name"] not in chosen:
            continue
        for n in result.names:
            if n in SCENARIO_FIELDS:
                field, factor = SCENARIO_FIELDS[n]
                v = np.asarray(result.estimate[n], np.float64) * factor
                agent[field] = [float(x) for x in v] if v.ndim else float(v)
    notes = [f"# Written by `formation fit` from {log_name or 'a log'} into the template {src.name}."]
    notes += [f"# fitted {label} = {est:.6g} +- {std:.3g} {lookup(n).unit}" for n in result.names for label, _, est, std in _elements(result, n)]
    notes += [f"# {n}: no scenario field for it; not applied to the agents." for n in left_out]
    path = Path(path)
    path.write_text("\n".join(notes) + "\n" + tomli_w.dumps(raw), encoding="utf-8")
    load(path)  # what we wrote must be a valid scenario
    return path, left_out
