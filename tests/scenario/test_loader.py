"""Scenario files: bundled ones load; every invalid input is rejected before
anything runs, with the file, the dotted field path and the value named."""

import jax

jax.config.update("jax_enable_x64", True)

import pytest

from formation.scenario import ScenarioError, bundled_names, load, loads
from formation.scenario.dist import Fixed, Normal, Uniform

BUNDLED = (
    "initial_trial_v1",
    "open_loop_ramp_v1",
    "rendezvous_v1",
    "docking_v1",
    "docking_low_air_v1",
    "formation_v1",
    "chained_v1",
    "leader_path_v1",
    "fault_hold_dock_v1",
)

BASE = """
name = "x_v1"
duration_s = 10.0

[[agents]]
name = "a"
position_m = [1.0, 1.0]
pressure_bar = 200.0
controller = "pose_pd"

[[agents]]
name = "b"
position_m = [2.0, 2.0]
controller = "pose_pd"

[[phases]]
task = "fly"
duration_s = 10.0
"""


def test_bundled_scenarios_are_listed():
    assert set(BUNDLED) <= set(bundled_names())


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenario_loads(name):
    s = load(name)
    assert s.name == name
    assert s.n_agents >= 1 and len(s.phases) >= 1
    assert s.n_steps * s.control_dt_s == pytest.approx(s.duration_s)
    hash(s)  # static configuration: keys the jit cache


def test_base_is_valid(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text(BASE)
    s = load(p)
    assert s.agent_names == ("a", "b")
    assert s.phases[0].controllers[0].policy == "pose_pd"


def test_distribution_syntax_string_and_table_agree():
    s1 = loads(BASE.replace("pressure_bar = 200.0", 'pressure_bar = "uniform(190, 200)"'))
    s2 = loads(BASE.replace("pressure_bar = 200.0", "pressure_bar = { uniform = [190, 200] }"))
    assert s1.agents[0].pressure_bar == s2.agents[0].pressure_bar == Uniform(190.0, 200.0)
    s3 = loads(BASE.replace("pressure_bar = 200.0", 'pressure_bar = "normal(200, 2)"'))
    assert s3.agents[0].pressure_bar == Normal(200.0, 2.0)
    assert s3.agents[0].pressure_bar.support == (194.0, 206.0)
    assert loads(BASE).agents[0].pressure_bar == Fixed(200.0)


def _sub(old, new):
    assert old in BASE, old
    return BASE.replace(old, new, 1)


AGENT_B = 'name = "b"\nposition_m = [2.0, 2.0]\ncontroller = "pose_pd"'

# (TOML text, expected "field = value" fragment, expected message fragment)
INVALID = {
    "unknown top field": ('colour = "red"\n' + BASE, 'colour = "red"', "unknown field"),
    "negative pressure": (
        _sub(AGENT_B, AGENT_B + "\npressure_bar = -3.0"),
        "agents[1].pressure_bar = -3.0",
        "must be >= 0",
    ),
    "pressure below ambient": (
        _sub("pressure_bar = 200.0", "pressure_bar = 0.5"),
        "agents[0].pressure_bar = 0.5",
        "must be >= 1.01325 (bar absolute: a tank cannot start below the ambient",
    ),
    "distribution below ambient": (
        _sub("pressure_bar = 200.0", 'pressure_bar = "uniform(0.5, 3)"'),
        'agents[0].pressure_bar = "uniform(0.5, 3)"',
        "support [0.5, 3] must be >= 1.01325",
    ),
    "bearing flow not positive": (
        _sub("pressure_bar = 200.0", "pressure_bar = 200.0\nbearing_flow_kg_s = 0.0"),
        "agents[0].bearing_flow_kg_s = 0.0",
        "must be > 0",
    ),
    "exhaust velocity too high": (
        _sub("pressure_bar = 200.0", "pressure_bar = 200.0\nexhaust_velocity_m_s = 900.0"),
        "agents[0].exhaust_velocity_m_s = 900.0",
        "must be <= 800",
    ),
    "thermal not a bool": (BASE + "\n[air]\nthermal = 1\n", "air.thermal = 1", "must be true or false"),
    "pressure over the rating": (_sub("pressure_bar = 200.0", "pressure_bar = 301.0"), "agents[0].pressure_bar = 301.0", "must be <= 300"),
    "distribution over the rating": (
        _sub("pressure_bar = 200.0", 'pressure_bar = "normal(290, 10)"'),
        'agents[0].pressure_bar = "normal(290, 10)"',
        "support [260, 320] must be <= 300",
    ),
    "pose off the table (low)": (_sub("position_m = [1.0, 1.0]", "position_m = [0.1, 1.0]"), "agents[0].position_m[0] = 0.1", "must be >= 0.175"),
    "pose off the table (high)": (_sub("position_m = [1.0, 1.0]", "position_m = [1.0, 3.9]"), "agents[0].position_m[1] = 3.9", "must be <= 3.825"),
    "pose distribution off the table": (
        _sub("position_m = [1.0, 1.0]", 'position_m = ["uniform(0.0, 1.0)", 1.0]'),
        'agents[0].position_m[0] = "uniform(0.0, 1.0)"',
        "must be >= 0.175",
    ),
    "wrong type": (_sub("duration_s = 10.0", 'duration_s = "long"'), 'duration_s = "long"', "must be a number"),
    "bool is not a number": (_sub("duration_s = 10.0", "duration_s = true"), "duration_s = true", "must be a number"),
    "unknown policy": (_sub('controller = "pose_pd"', 'controller = "magic"'), 'agents[0].controller.policy = "magic"', "unknown policy"),
    "unknown gain": (
        _sub('controller = "pose_pd"', 'controller = { policy = "pose_pd", gains = { omega = 1.0 } }'),
        "agents[0].controller.gains.omega = 1.0",
        "unknown field",
    ),
    "gain out of range": (
        _sub('controller = "pose_pd"', 'controller = { policy = "pose_pd", gains = { zeta = -1.0 } }'),
        "agents[0].controller.gains.zeta = -1.0",
        "must be > 0",
    ),
    "unknown task": (_sub('task = "fly"', 'task = "dance"'), 'phases[0].task = "dance"', "unknown task"),
    "unknown agent in a phase": (
        _sub('task = "fly"', 'task = "fly"\nagents = ["a", "zz"]'),
        'phases[0].agents[1] = "zz"',
        "unknown agent",
    ),
    "unknown docking chaser": (
        _sub('task = "fly"\nduration_s = 10.0', 'task = "docking"\nchaser = "zz"\ntarget = "b"'),
        'phases[0].chaser = "zz"',
        "unknown agent",
    ),
    "task field of another task": (
        _sub('task = "fly"', 'task = "fly"\nradius_m = 0.5'),
        "phases[0].radius_m = 0.5",
        "unknown field",
    ),
    "overlapping start": (_sub("position_m = [2.0, 2.0]", "position_m = [1.2, 1.0]"), "agents[1].position_m = [1.2, 1.0]", "can overlap"),
    "bad distribution": (_sub("pressure_bar = 200.0", 'pressure_bar = "uniform(1)"'), 'agents[0].pressure_bar = "uniform(1)"', "uniform(a, b)"),
    "bad edge mode": (BASE + '\n[table]\nedge = "wall"\n', 'table.edge = "wall"', "must be one of"),
    "restitution over 1": (BASE + "\n[table]\nrestitution = 1.5\n", "table.restitution = 1.5", "must be <= 1"),
    "unknown sensing field": (BASE + "\n[sensing]\nrange_km = 1.0\n", "sensing.range_km = 1.0", "unknown field"),
    "thruster number": (_sub('controller = "pose_pd"', 'controller = "pose_pd"\nstuck_closed = [9]'), "agents[0].stuck_closed[0] = 9", "must be <= 8"),
    "negative timeout": (_sub('task = "fly"', 'task = "fly"\ntimeout_s = -1.0'), "phases[0].timeout_s = -1.0", "must be > 0"),
    "missing position": (_sub("position_m = [1.0, 1.0]\n", ""), "agents[0].position_m", "required field is missing"),
    "unversioned name": (_sub('name = "x_v1"', 'name = "Docking"'), 'name = "Docking"', "versioned"),
    "duplicate agent": (_sub('name = "b"', 'name = "a"'), 'agents[1].name = "a"', "duplicate"),
    "mixed command kinds": (
        _sub('controller = "pose_pd"', 'controller = "rc_script"'),
        'phases[0].controllers = "pose_pd"',
        "one kind",
    ),
    "formation offset missing": (
        _sub('task = "fly"\nduration_s = 10.0', 'task = "formation"\noffsets_m = { a = [0.5, 0.0] }\nrms_limit_m = 0.1'),
        "phases[0].offsets_m.b",
        "required field is missing",
    ),
}


@pytest.mark.parametrize("case", list(INVALID), ids=list(INVALID))
def test_invalid_input_names_file_field_and_value(tmp_path, case):
    text, field, message = INVALID[case]
    p = tmp_path / "x.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load(p)
    msg = str(info.value)
    assert "x.toml: " in msg, msg
    assert f"x.toml: {field}" in msg, msg
    assert message in msg, msg
    assert isinstance(info.value, ValueError)


def test_invalid_toml_syntax():
    with pytest.raises(ScenarioError, match="<string>: not valid TOML"):
        loads("duration_s = = 3")


def test_unknown_bundled_name():
    with pytest.raises(FileNotFoundError, match="bundled"):
        load("no_such_scenario_v9")
