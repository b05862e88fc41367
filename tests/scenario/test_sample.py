"""Sampling: jittable and vmappable over keys, deterministic per key, every
dispersed value inside its support and retrievable by field path."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import pytest

from formation import dynamics
from formation.air import tank_pressure_bar
from formation.scenario import dispersed_fields, dispersion_names, load, loads, sample

TEXT = """
name = "s_v1"
duration_s = 5.0
[table]
tilt_mrad = "uniform(0.0, 0.05)"
[[agents]]
name = "a"
position_m = ["uniform(1.0, 1.5)", "normal(2.0, 0.1)"]
heading_deg = 90.0
velocity_m_s = [0.1, 0.0]
pressure_bar = "uniform(150, 200)"
thrust_scale = "normal(1.0, 0.05)"
stuck_closed = [3]
stuck_open = [8]
controller = "pose_pd"
[[agents]]
name = "b"
position_m = [3.0, 3.0]
controller = "idle"
[[phases]]
task = "fly"
duration_s = 5.0
"""


@pytest.fixture(scope="module")
def scenario():
    return loads(TEXT, source="s.toml")


@pytest.fixture(scope="module")
def batch(scenario):
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    f = jax.jit(jax.vmap(lambda k: sample(scenario, k)))
    return f(keys), f


def test_dispersion_names(scenario):
    names = dispersion_names(scenario)
    assert "agents[0].position_m[0]" in names and "agents[0].pressure_bar" in names
    assert "agents[0].thrust_scale[7]" in names  # a scalar distribution is drawn per thruster
    assert "agents[1].position_m[0]" not in names  # fixed values are not dispersion
    assert "table.tilt_mrad" in names


def test_values_inside_support_and_retrievable(scenario, batch):
    (wp, ws, run), _ = batch
    supports = dict((p, d.support) for p, d in dispersed_fields(scenario))
    for name in dispersion_names(scenario):
        v = np.asarray(run.dispersion[name])
        lo, hi = supports[name]
        assert v.shape == (64,)
        assert np.all(v >= lo - 1e-5) and np.all(v <= hi + 1e-5), name
        assert np.std(v) > 0, name
    np.testing.assert_allclose(ws.sliders.state[:, 0, 0], run.dispersion["agents[0].position_m[0]"], rtol=1e-6)
    p0 = jax.vmap(lambda air, ap: tank_pressure_bar(air, ap))(ws.sliders.air, wp.slider.air)
    np.testing.assert_allclose(p0[:, 0], run.dispersion["agents[0].pressure_bar"], rtol=1e-4)
    np.testing.assert_allclose(wp.slider.thrusters.thrust_scale[:, 0, 2], run.dispersion["agents[0].thrust_scale[2]"], rtol=1e-6)
    np.testing.assert_allclose(wp.table.tilt_rad, run.dispersion["table.tilt_mrad"] * 1e-3, rtol=1e-5)


def test_faults_velocity_and_fixed_values(batch):
    (wp, ws, _), _ = batch
    closed = np.asarray(wp.slider.thrusters.stuck_closed[0])
    opened = np.asarray(wp.slider.thrusters.stuck_open[0])
    assert closed[0].tolist() == [False, False, True, False, False, False, False, False]
    assert opened[0].tolist() == [False] * 7 + [True]
    assert not closed[1].any()
    s = np.asarray(ws.sliders.state[0, 0])
    # File velocities are inertial; the state holds body-frame velocities.
    np.testing.assert_allclose(np.asarray(dynamics.inertial_velocity(jnp.asarray(s))), [0.1, 0.0], atol=1e-6)
    np.testing.assert_allclose(s[2], np.pi / 2, rtol=1e-6)
    np.testing.assert_allclose(ws.sliders.state[:, 1, :2], np.full((64, 2), 3.0))


def test_deterministic_per_key(scenario, batch):
    (_, ws, run), f = batch
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    _, ws2, run2 = f(keys)
    np.testing.assert_array_equal(ws.sliders.state, ws2.sliders.state)
    one = sample(scenario, keys[5])
    np.testing.assert_allclose(one[1].sliders.state, ws.sliders.state[5], rtol=1e-6)
    assert not np.allclose(ws.sliders.state[0], ws.sliders.state[1])


def test_float32_by_default(scenario):
    wp, ws, _ = sample(scenario, jax.random.PRNGKey(1))
    assert ws.sliders.state.dtype == jnp.float32
    assert wp.slider.platform.mass_kg.dtype == jnp.float32


def test_world_configuration_from_file():
    s = load("rendezvous_v1")
    wp, _, _ = sample(s, jax.random.PRNGKey(0))
    assert wp.n_agents == 4 and wp.n_slots == 3 and wp.edge_mode == "bumper"
    assert float(wp.sensing.fov_rad) == pytest.approx(2 * np.pi)
    assert float(wp.sensing.range_m) == pytest.approx(6.0)


AIR_TEXT = TEXT.replace('controller = "pose_pd"\n[[agents]]', 'controller = "pose_pd"\nbearing_flow_kg_s = "uniform(1.5e-4, 1.7e-4)"\nexhaust_velocity_m_s = 400.0\n[[agents]]', 1)


def test_air_fields_reach_the_air_model():
    from formation.params import CALIBRATED_BEARING_FLOW_KG_S, DEFAULT_EXHAUST_VELOCITY_M_S

    sc = loads(AIR_TEXT + "\n[air]\nthermal = true\n", source="air.toml")
    wp, _, run = sample(sc, jax.random.PRNGKey(4), dtype=jnp.float64)
    air = wp.slider.air
    assert air.thermal  # static: one switch for every slider
    flow = float(run.dispersion["agents[0].bearing_flow_kg_s"])
    assert 1.5e-4 <= flow <= 1.7e-4
    np.testing.assert_allclose(np.asarray(air.bearing_flow_kg_s), [flow, CALIBRATED_BEARING_FLOW_KG_S], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(air.exhaust_velocity_m_s), [400.0, DEFAULT_EXHAUST_VELOCITY_M_S], rtol=1e-12)
    # Left out, the defaults: the same air as before the fields existed.
    assert not sample(loads(TEXT), jax.random.PRNGKey(4))[0].slider.air.thermal
