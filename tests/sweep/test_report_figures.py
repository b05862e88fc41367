"""Success against a swept condition (formation.sweep.report_figures): the bins'
counts against a hand count, the Wilson intervals, the names it accepts and refuses."""

import numpy as np
import pytest

from formation.sweep.report_figures import condition_rate, resolve_condition, slug, write_condition_figures
from formation.sweep.stats import wilson_interval


def _columns():
    rng = np.random.default_rng(3)
    tilt = rng.uniform(0.1, 1.0, 200)
    return {
        "success": tilt < 0.6,  # fails above 0.6 mrad
        "param.table.tilt_mrad": tilt,
        "param.agents.a.heading_deg": rng.uniform(-30, 30, 200),
        "param.agents.b.heading_deg": rng.uniform(-30, 30, 200),
        "param.agents.a.mass_kg": np.full(200, 4.436),  # not dispersed
    }


def test_equal_width_bins_count_by_hand():
    c = _columns()
    x, ok = c["param.table.tilt_mrad"], c["success"]
    r = condition_rate(x, ok, bins=5, lo=0.0, hi=1.5)
    np.testing.assert_allclose(r["edges"], [0.0, 0.3, 0.6, 0.9, 1.2, 1.5])
    for centre, n, k, lo, hi in zip(r["centre"], r["n"], r["k"], r["low"], r["high"]):
        inside = (x >= centre - 0.15) & (x < centre + 0.15)
        assert n == inside.sum() and k == ok[inside].sum()
        assert (lo, hi) == pytest.approx(wilson_interval(int(k), int(n)))
    assert len(r["centre"]) == 4  # the empty bin [1.2, 1.5) is left out
    assert r["rate"][0] == 1.0 and r["rate"][-1] == 0.0


def test_the_top_edge_falls_in_the_last_bin():
    r = condition_rate(np.array([0.0, 0.5, 1.0]), np.array([True, True, False]), bins=2)
    assert list(r["n"]) == [1, 2] and list(r["k"]) == [1, 1]


def test_names_resolve_or_list_the_dispersed():
    c = _columns()
    for name in ("table.tilt_mrad", "param.table.tilt_mrad", "tilt_mrad"):
        assert resolve_condition(c, name) == "param.table.tilt_mrad"
    with pytest.raises(ValueError, match="matches 2 columns"):
        resolve_condition(c, "heading_deg")
    with pytest.raises(ValueError, match=r"not a dispersed parameter.*table\.tilt_mrad"):
        resolve_condition(c, "agents.a.mass_kg")  # constant: nothing to plot against
    assert slug("param.agents.a.position_m[0]") == "agents_a_position_m_0"


def test_writes_one_png_per_condition(tmp_path):
    paths = write_condition_figures(_columns(), ["tilt_mrad", "agents.a.heading_deg"], tmp_path / "f", title="t")
    assert [p.name for p in paths] == ["sweep_success_vs_table_tilt_mrad.png", "sweep_success_vs_agents_a_heading_deg.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)
