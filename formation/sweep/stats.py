"""Statistics of a sweep: Wilson intervals, quantiles, and the summary table.

Promises:

* :func:`wilson_interval` is the Wilson score interval of a binomial proportion
  (it stays inside [0, 1] and is sensible at 0 or N successes, unlike the
  normal approximation).
* :func:`summarize` reads only the result columns documented in
  ``docs/sweeps.md`` (``success``, ``phase.<name>.success``,
  ``time_to_success_s``, ``air_used_kg.<agent>``, ``collisions``,
  ``contact_events``, ``peak_impact_m_s``, ``min_separation_m``,
  ``groundings``, ``failure_reason``), so the table printed by
  ``formation sweep`` and ``formation report`` is the same function of the same
  rows, and a success rate in it *is* the mean of its column.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

#: Two-sided 95 % standard normal quantile.
Z_95 = 1.959963984540054
#: Quantiles shown in the summary table.
QUANTILES = (0.05, 0.5, 0.95)


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion.

    Args:
        successes: number of successes ``k``.
        n: number of trials (``0`` gives ``(nan, nan)``).
        z: standard normal quantile (1.96 for 95 %).

    Returns:
        ``(low, high)`` bounds of the proportion, in [0, 1].
    """
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes}")
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    # The interval contains p; clamp float rounding at k = 0 or k = n.
    return (max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half)))


@dataclasses.dataclass(frozen=True)
class RateRow:
    """One success rate: ``k`` of ``n`` with its Wilson 95 % interval."""

    name: str
    successes: int
    n: int
    low: float
    high: float

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else math.nan


@dataclasses.dataclass(frozen=True)
class QuantileRow:
    """Quantiles of one metric over the runs where it is defined (finite)."""

    name: str
    unit: str
    count: int
    quantiles: tuple[float, ...]
    mean: float


@dataclasses.dataclass(frozen=True)
class Summary:
    """Everything the summary table shows (see :func:`format_summary`)."""

    n_runs: int
    rates: tuple[RateRow, ...]
    metrics: tuple[QuantileRow, ...]
    collisions: int
    runs_with_collision: int
    groundings: int
    runs_with_grounding: int
    failure_reasons: tuple[tuple[str, int], ...]
    title: str = ""
    contact_events: int = 0
    runs_with_contact: int = 0


def _rate(name: str, values: np.ndarray) -> RateRow:
    values = np.asarray(values, dtype=bool)
    k, n = int(values.sum()), int(values.size)
    low, high = wilson_interval(k, n)
    return RateRow(name, k, n, low, high)


def _quantiles(name: str, unit: str, values: np.ndarray, scale: float = 1.0) -> QuantileRow:
    v = np.asarray(values, dtype=np.float64) * scale
    v = v[np.isfinite(v)]
    if v.size == 0:
        return QuantileRow(name, unit, 0, tuple(math.nan for _ in QUANTILES), math.nan)
    return QuantileRow(name, unit, int(v.size), tuple(float(q) for q in np.quantile(v, QUANTILES)), float(v.mean()))


def summarize(columns: dict[str, np.ndarray], title: str = "") -> Summary:
    """Summary statistics of a sweep's rows.

    Args:
        columns: column name -> ``(runs,)`` array, as read from the results file
            (:func:`formation.sweep.store.read_columns`).
        title: a heading for the table.

    Returns:
        A :class:`Summary`.
    """
    n = len(columns["run_id"])
    rates = [_rate(f"phase {k[len('phase.'):-len('.success')]}", v) for k, v in columns.items()
             if k.startswith("phase.") and k.endswith(".success")]
    rates.append(_rate("overall", columns["success"]))
    metrics = [_quantiles("time to success", "s", columns["time_to_success_s"])]
    phase_times = [k for k in columns if k.startswith("phase.") and k.endswith(".time_s")]
    if len(phase_times) > 1:  # with one phase it is the time to success
        for k in phase_times:
            metrics.append(_quantiles(f"time to {k[len('phase.'):-len('.time_s')]}", "s", columns[k]))
    for k, v in columns.items():
        if k.startswith("air_used_kg."):
            # One unit rule: the column's unit (its name's suffix) is the table's.
            metrics.append(_quantiles(f"air used {k[len('air_used_kg.'):]}", "kg", v))
    for k, label, unit in (("peak_impact_m_s", "peak impact speed", "m/s"), ("min_separation_m", "min separation", "m")):
        if k in columns:  # results written before contact events lack them
            metrics.append(_quantiles(label, unit, columns[k]))
    coll = np.asarray(columns.get("collisions", np.zeros(n)), dtype=np.int64)
    touch = np.asarray(columns.get("contact_events", np.zeros(n)), dtype=np.int64)
    grnd = np.asarray(columns.get("groundings", np.zeros(n)), dtype=np.int64)
    reasons: dict[str, int] = {}
    for r in columns.get("failure_reason", []):
        if r:
            reasons[str(r)] = reasons.get(str(r), 0) + 1
    return Summary(
        n_runs=n,
        rates=tuple(rates),
        metrics=tuple(metrics),
        collisions=int(coll.sum()),
        runs_with_collision=int((coll > 0).sum()),
        groundings=int(grnd.sum()),
        runs_with_grounding=int((grnd > 0).sum()),
        failure_reasons=tuple(sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0]))),
        title=title,
        contact_events=int(touch.sum()),
        runs_with_contact=int((touch > 0).sum()),
    )


def _pct(x: float) -> str:
    return "   nan" if math.isnan(x) else f"{100 * x:6.2f}"


def _num(x: float) -> str:
    return f"{x:9.3g}" if math.isfinite(x) else f"{'-':>9}"


def format_summary(s: Summary) -> str:
    """The summary as a plain-text table (what ``formation sweep`` prints)."""
    lines = []
    if s.title:
        lines.append(s.title)
    width = max([len(r.name) for r in s.rates] + [len(m.name) + len(m.unit) + 3 for m in s.metrics] + [16])
    lines.append(f"{'success':<{width}}  {'runs':>13}  {'rate %':>6}  {'95% CI (Wilson) %':>17}")
    for r in s.rates:
        lines.append(f"{r.name:<{width}}  {r.successes:>6d}/{r.n:<6d}  {_pct(r.rate)}  [{_pct(r.low)}, {_pct(r.high)}]")
    lines.append("")
    qh = "  ".join(f"{'p' + format(100 * q, 'g'):>9}" for q in QUANTILES)
    lines.append(f"{'metric':<{width}}  {'runs':>6}  {qh}  {'mean':>9}")
    for m in s.metrics:
        name = f"{m.name} [{m.unit}]"
        qs = "  ".join(_num(q) for q in m.quantiles)
        lines.append(f"{name:<{width}}  {m.count:>6d}  {qs}  {_num(m.mean)}")
    lines.append("")
    lines.append(f"contact events: {s.contact_events} in {s.runs_with_contact} of {s.n_runs} runs; "
                 f"collision impulses: {s.collisions} in {s.runs_with_collision} of {s.n_runs} runs; "
                 f"groundings: {s.groundings} in {s.runs_with_grounding} of {s.n_runs} runs")
    if s.failure_reasons:
        lines.append("failures: " + ", ".join(f"{name} {count}" for name, count in s.failure_reasons))
    return "\n".join(lines)
