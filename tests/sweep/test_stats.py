"""Wilson intervals and the summary table (no simulation)."""

import math

import numpy as np
import pytest

from formation.sweep.stats import format_summary, summarize, wilson_interval

# Reference values of the Wilson score interval at z = 1.959964 (as tabulated,
# e.g., by statsmodels' proportion_confint(method="wilson")), to 5 digits.
WILSON_TOL = 1e-5


@pytest.mark.parametrize(
    "k, n, low, high",
    [(0, 10, 0.0, 0.27753), (5, 10, 0.23659, 0.76341), (10, 10, 0.72247, 1.0)],
)
def test_wilson_reference(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert abs(lo - low) < WILSON_TOL and abs(hi - high) < WILSON_TOL


@pytest.mark.parametrize("k, n", [(1, 3), (81, 263), (999, 1000)])
def test_wilson_bounds_solve_the_score_equation(k, n):
    """Both bounds p satisfy (k/n - p)^2 = z^2 p (1 - p) / n."""
    z = 1.959963984540054
    for p in wilson_interval(k, n):
        assert abs((k / n - p) ** 2 - z * z * p * (1 - p) / n) < 1e-12


def test_wilson_edges():
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_summary_counts_and_table():
    cols = {
        "run_id": np.arange(4),
        "success": np.array([True, False, True, True]),
        "phase.a.success": np.array([True, False, True, True]),
        "time_to_success_s": np.array([1.0, np.nan, 2.0, 3.0]),
        "air_used_kg.s1": np.array([0.01, 0.02, 0.03, 0.04]),
        "collisions": np.array([0, 2, 0, 1]),
        "groundings": np.array([0, 1, 0, 0]),
        "failure_reason": np.array(["", "a: grounded", "", ""], dtype=object),
    }
    s = summarize(cols)
    overall = s.rates[-1]
    assert (overall.successes, overall.n) == (3, 4)
    assert s.collisions == 3 and s.runs_with_collision == 2 and s.runs_with_grounding == 1
    assert s.metrics[0].count == 3 and s.metrics[0].quantiles[1] == 2.0
    text = format_summary(s)
    assert "75.00" in text and "a: grounded 1" in text and "air used s1 [kg]" in text
