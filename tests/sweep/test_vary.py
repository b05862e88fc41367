"""``--vary`` parsing and validation against the real scenario loader (no runs)."""

import pytest

from formation.cli import main
from formation.sweep import make_spec
from formation.sweep.runner import prepare
from formation.sweep.vary import apply_overrides, parse_override


def _prepare(*vary, scenario="rendezvous_v1", **kw):
    return prepare(make_spec(scenario, runs=4, vary=vary, **kw))


def test_override_reaches_the_scenario():
    sc = _prepare(
        "agents.s2.mass_kg=normal(4.436,0.05)",
        "agents.*.pressure_bar=uniform(150,200)",
        "table.tilt_mrad=uniform(0,1)",
        "agents.0.position_m[0]=uniform(0.9,1.1)",
        "agents[3].thrust_scale=0.9",
        "agents.s1.stuck_closed=[3]",
        "sensing.position_std_m=0.01",
    )
    assert (sc.agents[1].mass_kg.mean, sc.agents[1].mass_kg.std) == (4.436, 0.05)
    assert all((a.pressure_bar.low, a.pressure_bar.high) == (150.0, 200.0) for a in sc.agents)
    assert sc.table.tilt_mrad.high == 1.0
    assert sc.agents[0].position_m[0].low == 0.9
    assert all(d.value == 0.9 for d in sc.agents[3].thrust_scale)
    assert sc.agents[0].stuck_closed == (3,)
    assert sc.sensing.position_std_m.value == 0.01  # sensing noise is dispersible (a Fixed value here)


def test_per_thruster_and_controller_short_forms_expand():
    # docking_v1 writes thrust_scale as one distribution and the chaser's
    # controller as a bare policy name.
    sc = _prepare("agents.chaser.thrust_scale[2]=uniform(0,1)", "agents.chaser.misalignment_deg[7]=2",
                  "agents.chaser.controller.gains.max_speed_m_s=0.05", scenario="docking_v1")
    chaser = sc.agents[0]
    assert chaser.thrust_scale[2].high == 1.0 and chaser.thrust_scale[0].std == 0.03
    assert chaser.misalignment_deg[7].value == 2.0 and chaser.misalignment_deg[6].std == 1.0
    assert chaser.controller.policy == "docking_approach"
    assert chaser.controller.gain_dict()["max_speed_m_s"] == 0.05


def test_policy_override():
    sc = _prepare(scenario="goto_v1", policy="pose_pd")
    assert {c.policy for ph in sc.phases for c in ph.controllers} == {"pose_pd"}


@pytest.mark.parametrize(
    "arg, words",
    [
        ("agents.s1.mas_kg=normal(4.4,0.05)", ["agents.s1.mas_kg", "unknown field"]),
        ("agents.bob.mass_kg=1.0", ["agents.bob.mass_kg", "no agents named 'bob'"]),
        ("agents.s1.mass_kg=gamma(1,2)", ["agents.s1.mass_kg", "unknown distribution 'gamma'"]),
        ("agents.s1.mass_kg=normal(4.4)", ["agents.s1.mass_kg", "two numbers"]),
        ("agents.s1.mass_kg=normal(4.4,x)", ["agents.s1.mass_kg", "'x' is not a number"]),
        ("agents.*.pressure_bar=uniform(100,400)", ["agents.*.pressure_bar", "must be <= 300"]),
        ("agents.s1.mass_kg=normal(1,1)", ["agents.s1.mass_kg", "support"]),
        ("tabel.tilt_mrad=1", ["tabel.tilt_mrad", "unknown field"]),
        ("sensing.range_m=uniform(0,1)", ["sensing.range_m", "must be a number"]),
        ("agents.s1.position_m[5]=1.0", ["agents.s1.position_m[5]", "out of range"]),
        ("agents.s1.mass_kg", ["agents.s1.mass_kg", "NAME=DIST"]),
        ("agents.s1.mass_kg=", ["agents.s1.mass_kg=", "NAME=DIST"]),
    ],
)
def test_bad_vary_is_rejected_with_its_name(arg, words):
    with pytest.raises(ValueError) as info:
        _prepare(arg)
    for w in words:
        assert w in str(info.value)


def test_bad_vary_on_the_command_line(capsys, tmp_path):
    rc = main(["sweep", "goto_v1", "--runs", "4", "--vary", "agents.s1.mass_kg=weibull(1,2)",
               "--out", str(tmp_path / "x.parquet")])
    err = capsys.readouterr().err
    assert rc == 2 and "agents.s1.mass_kg=weibull(1,2)" in err and "Traceback" not in err
    assert not (tmp_path / "x.parquet.parts").exists()


def test_bad_policy_named():
    with pytest.raises(ValueError, match="--policy 'warp_drive'"):
        _prepare(scenario="goto_v1", policy="warp_drive")


def test_apply_does_not_touch_the_input():
    doc = {"agents": [{"name": "a", "position_m": [1, 1]}]}
    new, touched = apply_overrides(doc, (parse_override("agents.a.position_m[1]=uniform(1,2)"),))
    assert doc["agents"][0]["position_m"] == [1, 1]
    assert new["agents"][0]["position_m"][1] == "uniform(1, 2)"
    assert list(touched) == ["agents[0].position_m[1]"]


def test_ray_missing_says_how_to_install(monkeypatch):
    import sys

    from formation.sweep.backends import make_backend

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(ValueError, match=r'pip install "formation\[ray\]"'):
        make_backend("ray")
