"""Physical invariants of formation.world.step: edges, contacts, tilt, grounding,
drop mode, delay, and jit/vmap over environments."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from formation import slider as slider_mod  # noqa: E402
from formation.params import default_params  # noqa: E402
from formation.world import broadphase  # noqa: E402
from formation.world import (  # noqa: E402
    STANDARD_GRAVITY_M_S2,
    agent_slider_params,
    default_world_params,
    initial_world_state,
    step,
    step_motion,
    step_wrench,
)

F64 = jnp.float64
ENERGY_RTOL = 1e-4  # brief: restitution 1 conserves kinetic energy to 1e-4 relative
MOMENTUM_ATOL = 1e-9  # kg m/s, float64 rounding of a few impulses
INSIDE_ATOL = 1e-12  # m
KEY = jax.random.key(0)

# One jitted function per static configuration, reused by every test.
STEP = jax.jit(step)
STEP_MOTION = jax.jit(step_motion)


def quiet(n_agents, **kw):
    """Float64 world with no thrust noise and per-substep traces."""
    kw.setdefault("thrust_noise_std", 0.0)
    kw.setdefault("trace_substeps", True)
    return default_world_params(n_agents, F64, **kw)


def state_of(params, rows, pressure=200.0):
    """rows: list of [x, y, theta, vx_inertial, vy_inertial, r] (velocities inertial)."""
    rows = np.asarray(rows, float)
    th = rows[:, 2]
    c, s = np.cos(th), np.sin(th)
    body = np.stack([c * rows[:, 3] + s * rows[:, 4], -s * rows[:, 3] + c * rows[:, 4]], -1)
    st = np.concatenate([rows[:, :3], body, rows[:, 5:6]], -1)
    return initial_world_state(params, st, pressure)


def v_inertial(state6):
    th = state6[..., 2]
    c, s = jnp.cos(th), jnp.sin(th)
    return jnp.stack([c * state6[..., 3] - s * state6[..., 4], s * state6[..., 3] + c * state6[..., 4]], -1)


def off(n_agents):
    return jnp.zeros((n_agents, 8), F64)


def run(params, state, steps, command=None):
    command = off(params.n_agents) if command is None else command
    traces, events = [], []
    for i in range(steps):
        state, ev = STEP(params, state, command, key=jax.random.fold_in(KEY, i))
        traces.append(np.asarray(ev.trace.state))
        events.append(ev)
    return state, np.concatenate(traces), events


@pytest.mark.parametrize("speed", [5.0, 40.0])
@pytest.mark.parametrize("restitution", [0.0, 1.0])
def test_fast_slider_never_leaves_table(speed, restitution):
    params = quiet(1, edge_restitution=restitution)
    state = state_of(params, [[3.5, 2.5, 0.3, speed, 0.6 * speed, 0.5]])
    _, trace, events = run(params, state, 4)
    r = float(params.slider.platform.radius_m[0])
    xy = trace[:, 0, :2]
    assert np.all(xy >= r - INSIDE_ATOL) and np.all(xy <= 4.0 - r + INSIDE_ATOL)
    assert events[0].edge_hit[0]


def test_edge_bounce_restitution():
    params1 = quiet(1, edge_restitution=1.0)
    rows = [[3.0, 2.0, 0.7, 2.0, 0.5, 0.0]]
    s0 = state_of(params1, rows)
    s1, _, ev = run(params1, s0, 1)
    v0, v1 = v_inertial(s0.sliders.state)[0], v_inertial(s1.sliders.state)[0]
    assert ev[0].edge_hit[0]
    np.testing.assert_allclose(jnp.sum(v1**2), jnp.sum(v0**2), rtol=ENERGY_RTOL)
    np.testing.assert_allclose(v1, [-2.0, 0.5], rtol=1e-9)
    params0 = params1.replace(table=params1.table.replace(edge_restitution=jnp.asarray(0.0, F64)))
    s1, _, _ = run(params0, s0, 1)
    v1 = v_inertial(s1.sliders.state)[0]
    np.testing.assert_allclose(v1, [0.0, 0.5], atol=1e-12)  # no normal velocity, tangential kept
    np.testing.assert_allclose(s1.sliders.state[0, 0], 4.0 - 0.175, atol=1e-12)


def _momentum(params, state6):
    return jnp.sum(params.slider.platform.mass_kg[:, None] * v_inertial(state6), axis=0)


def _energy(params, state6):
    return 0.5 * jnp.sum(params.slider.platform.mass_kg * jnp.sum(v_inertial(state6) ** 2, -1))


@pytest.mark.parametrize("offset_m", [0.0, 0.2], ids=["head_on", "glancing"])
def test_slider_contact_conserves_momentum_and_energy(offset_m):
    params = quiet(2, contact_restitution=1.0)
    # Unequal masses: momentum conservation must use each slider's mass.
    mass = params.slider.platform.mass_kg.at[1].set(2.0 * 4.436)
    params = params.replace(slider=params.slider.replace(platform=params.slider.platform.replace(mass_kg=mass)))
    s0 = state_of(params, [[1.5, 2.0, 0.1, 1.0, 0.0, 0.0], [2.5, 2.0 + offset_m, -0.4, -0.5, 0.1, 0.0]])
    s1, trace, events = run(params, s0, 2)
    hit = np.any([np.asarray(e.collided_with) for e in events], axis=0)
    assert hit[0, 1] and hit[1, 0]
    np.testing.assert_allclose(_momentum(params, s1.sliders.state), _momentum(params, s0.sliders.state), atol=MOMENTUM_ATOL)
    np.testing.assert_allclose(_energy(params, s1.sliders.state), _energy(params, s0.sliders.state), rtol=ENERGY_RTOL)
    gap = np.linalg.norm(trace[:, 0, :2] - trace[:, 1, :2], axis=-1)
    assert np.all(gap >= 0.35 - 1e-9)  # no overlap survives a substep
    assert int(s1.collision_count[0]) == int(s1.collision_count[1]) >= 1


def test_inelastic_contact_leaves_no_normal_velocity():
    params = quiet(2, contact_restitution=0.0)
    s0 = state_of(params, [[1.5, 2.0, 0.0, 1.0, 0.0, 0.0], [2.5, 2.0, 0.0, -0.5, 0.0, 0.0]])
    s1, _, _ = run(params, s0, 1)
    np.testing.assert_allclose(v_inertial(s1.sliders.state), [[0.25, 0.0], [0.25, 0.0]], atol=1e-9)
    p, v = s1.sliders.state[:, :2], v_inertial(s1.sliders.state)
    n = (p[1] - p[0]) / jnp.linalg.norm(p[1] - p[0])
    assert abs(float(jnp.dot(v[1] - v[0], n))) < 1e-9
    np.testing.assert_allclose(_momentum(params, s1.sliders.state), _momentum(params, s0.sliders.state), atol=MOMENTUM_ATOL)


def test_tilted_table_accelerates_at_g_sin_tilt():
    tilt, azimuth = 0.002, 0.6
    params = quiet(1, tilt_rad=tilt, tilt_azimuth_rad=azimuth)
    s0 = state_of(params, [[2.0, 2.0, 1.1, 0.0, 0.0, 0.0]])
    s1, _, _ = run(params, s0, 1)
    a = STANDARD_GRAVITY_M_S2 * np.sin(tilt) * np.array([np.cos(azimuth), np.sin(azimuth)])
    t = 0.5
    np.testing.assert_allclose(v_inertial(s1.sliders.state)[0], a * t, rtol=1e-9)
    np.testing.assert_allclose(s1.sliders.state[0, :2], np.array([2.0, 2.0]) + 0.5 * a * t**2, rtol=1e-9)


def test_grounded_slider_stops_and_is_immovable():
    params = quiet(2, contact_restitution=1.0)
    s0 = state_of(params, [[1.5, 2.0, 0.0, 1.0, 0.0, 0.0], [2.3, 2.0, 0.0, 0.3, 0.0, 0.0]])
    # Slider 1 has an empty tank: grounded, stopped on the spot, a wall to slider 0.
    s0 = s0.replace(sliders=s0.sliders.replace(grounded=jnp.array([False, True])))
    s1, trace, events = run(params, s0, 1)
    np.testing.assert_allclose(trace[:, 1, 3:], 0.0, atol=0.0)
    np.testing.assert_allclose(trace[:, 1, :2], np.broadcast_to([2.3, 2.0], trace[:, 1, :2].shape), atol=0.0)
    assert bool(events[0].collided_with[0, 1])
    np.testing.assert_allclose(v_inertial(s1.sliders.state)[0], [-1.0, 0.0], atol=1e-9)
    assert bool(events[0].grounded[1]) and not bool(events[0].newly_grounded[1])


def test_low_pressure_grounds():
    params = quiet(1)
    # Just above the lift threshold: 5 bar gauge on the bearings, 6.01325 bar absolute.
    s0 = state_of(params, [[2.0, 2.0, 0.0, 0.5, 0.0, 0.1]], pressure=6.0134)
    s1, trace, events = run(params, s0, 2)
    assert bool(s1.sliders.grounded[0])
    assert any(bool(e.newly_grounded[0]) for e in events)
    np.testing.assert_allclose(trace[-1, 0, 3:], 0.0, atol=0.0)


def test_drop_mode_loses_slider():
    params = quiet(2, edge_mode="drop")
    s0 = state_of(params, [[3.5, 2.0, 0.0, 2.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]])
    s1, trace, events = run(params, s0, 1)
    assert bool(s1.lost[0]) and not bool(s1.lost[1])
    assert bool(events[0].newly_lost[0]) and bool(events[0].edge_hit[0])
    np.testing.assert_allclose(s1.sliders.state[0, 0], 4.0, atol=1e-12)  # stopped on the edge line
    assert np.all(trace[:, 0, :2] <= 4.0) and np.all(trace[:, 0, :2] >= 0.0)
    s2, _, events2 = run(params, s1, 1, command=jnp.full((2, 8), 0.7))
    np.testing.assert_array_equal(s2.sliders.state[0], s1.sliders.state[0])  # frozen
    assert float(events2[0].air_used_kg[0]) == 0.0 and float(events2[0].air_used_kg[1]) > 0.0
    assert not bool(events2[0].newly_lost[0])


def test_matches_single_slider_control_step():
    """Far from edges and others, one agent flies exactly formation.slider.control_step."""
    params = quiet(1)
    s0 = state_of(params, [[2.0, 2.0, 0.4, 0.05, -0.02, 0.01]])
    command = jnp.array([[0.7, 0.2, 0.0, 0.35, 0.1, 0.0, 0.6, 0.05]], F64)
    s1, ev = STEP(params, s0, command, key=KEY)
    one = default_params(F64)
    ref, ref_trace = slider_mod.control_step(one, jax.tree.map(lambda x: x[0], s0.sliders), command[0])
    np.testing.assert_allclose(s1.sliders.state[0], ref.state, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(s1.sliders.air.mass_kg[0], ref.air.mass_kg, rtol=1e-14)
    np.testing.assert_allclose(ev.valve_open_fraction[0] * 0.5, ref_trace.valve_open_s, rtol=1e-12)
    np.testing.assert_allclose(ev.air_used_kg[0], ref_trace.air_used_kg, rtol=1e-12)
    np.testing.assert_allclose(ev.thrust_mean_n[0] * 0.5, ref_trace.impulse_n_s, rtol=1e-12)


def test_command_delay_shifts_the_valve_pattern():
    params = quiet(1, command_delay_substeps=3)
    s0 = state_of(params, [[2.0, 2.0, 0.0, 0.0, 0.0, 0.0]])
    on = jnp.full((1, 8), 0.35)  # half of each 10-substep period
    s1, ev1 = STEP(params, s0, on, key=KEY)
    s2, ev2 = STEP(params, s1, off(1), key=KEY)
    v1, v2 = np.asarray(ev1.trace.valve_open[:, 0, 0]), np.asarray(ev2.trace.valve_open[:, 0, 0])
    expected = (np.arange(50) % 10) < 5
    np.testing.assert_array_equal(v1, np.concatenate([[False] * 3, expected[:47]]))
    np.testing.assert_array_equal(v2, np.concatenate([expected[47:], [False] * 47]))


def test_thrust_noise_is_seeded():
    params = default_world_params(2, F64, thrust_noise_std=0.1)
    s0 = state_of(params, [[1.0, 1.0, 0.0, 0.0, 0.0, 0.0], [3.0, 3.0, 0.0, 0.0, 0.0, 0.0]])
    cmd = jnp.full((2, 8), 0.7)
    a, ea = STEP(params, s0, cmd, key=KEY)
    b, eb = STEP(params, s0, cmd, key=KEY)
    c, ec = STEP(params, s0, cmd, key=jax.random.key(1))
    np.testing.assert_array_equal(a.sliders.state, b.sliders.state)
    assert not np.allclose(ea.thrust_mean_n, ec.thrust_mean_n)
    assert ea.trace is None


def test_vmap_over_environments_matches_loop():
    """vmap over environments (states, commands, keys and dispersed parameters)
    equals stepping each environment alone."""
    params = default_world_params(2, F64, thrust_noise_std=0.05)
    rng = np.random.default_rng(3)
    n_env = 3
    rows = np.zeros((n_env, 2, 6))
    rows[..., :2] = [[1.2, 2.0], [2.2, 2.05]]
    rows[..., 3] = rng.normal(0, 1, (n_env, 2))
    states = jax.vmap(lambda s: initial_world_state(params, s, 200.0))(jnp.asarray(rows))
    cmd = jnp.asarray(rng.uniform(0, 0.7, (n_env, 2, 8)))
    keys = jax.random.split(KEY, n_env)
    # Dispersed parameters: one mass per environment.
    mass = jnp.array([3.0, 4.436, 6.0])[:, None] * jnp.ones((1, 2))
    p_batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (n_env,) + jnp.shape(x)), params)
    p_batch = p_batch.replace(slider=p_batch.slider.replace(platform=p_batch.slider.platform.replace(mass_kg=mass)))
    out, ev = jax.jit(jax.vmap(lambda p, s, c, k: step(p, s, c, key=k)))(p_batch, states, cmd, keys)
    assert out.sliders.state.shape == (n_env, 2, 6)
    for e in range(n_env):
        one = jax.tree.map(lambda x: x[e], (p_batch, states))
        ref, ref_ev = STEP(one[0], one[1], cmd[e], key=keys[e])
        np.testing.assert_allclose(out.sliders.state[e], ref.sliders.state, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(ev.collided_with[e], ref_ev.collided_with)
    assert bool(ev.collided_with[:, 0, 1].any())
    assert not np.allclose(out.sliders.state[0], out.sliders.state[2])


# Enough environments that the contact gate gathers the tables that need it
# (formation.world.broadphase.when_any); one jitted function for both counts.
N_GATHERED_ENVS = 2 * broadphase.COMPACT_MIN_BATCH
STEP_ENVS = jax.jit(jax.vmap(lambda p, s, c, k: step(p, s, c, key=k), in_axes=(None, 0, 0, 0)))


@pytest.mark.parametrize("n_colliding", [5, N_GATHERED_ENVS // 2], ids=["gathered", "whole-batch"])
def test_vmap_over_many_environments_matches_loop(n_colliding):
    """A large batch whose contact work runs on the colliding tables only (a
    few: gathered and scattered back) or on the whole batch (many) equals
    stepping each environment alone."""
    params = default_world_params(2, F64, thrust_noise_std=0.05)
    rng = np.random.default_rng(n_colliding)
    colliding = np.zeros(N_GATHERED_ENVS, bool)
    colliding[rng.choice(N_GATHERED_ENVS, n_colliding, replace=False)] = True
    rows = np.zeros((N_GATHERED_ENVS, 2, 6))
    rows[..., :2] = np.where(colliding[:, None, None], [[1.4, 2.0], [2.0, 2.05]], [[1.0, 1.0], [3.0, 3.0]])
    rows[..., 3] = np.where(colliding[:, None], [1.0, -1.0], 0.0) * rng.uniform(0.5, 1.0, (N_GATHERED_ENVS, 1))
    states = jax.vmap(lambda s: initial_world_state(params, s, 200.0))(jnp.asarray(rows))
    cmd = jnp.asarray(rng.uniform(0, 0.2, (N_GATHERED_ENVS, 2, 8)))
    keys = jax.random.split(KEY, N_GATHERED_ENVS)
    out, ev = STEP_ENVS(params, states, cmd, keys)
    np.testing.assert_array_equal(np.asarray(ev.collided_with[:, 0, 1]), colliding)
    for e in range(N_GATHERED_ENVS):
        ref, ref_ev = STEP(params, jax.tree.map(lambda x: x[e], states), cmd[e], key=keys[e])
        np.testing.assert_allclose(out.sliders.state[e], ref.sliders.state, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(ev.pair_contact_events[e], ref_ev.pair_contact_events)
        np.testing.assert_allclose(ev.impact_speed_m_s[e], ref_ev.impact_speed_m_s, rtol=1e-12, atol=1e-12)


def test_step_motion_forward():
    params = quiet(1, trace_substeps=False)
    s0 = state_of(params, [[2.0, 2.0, 0.5, 0.0, 0.0, 0.0]])
    s1, ev = STEP_MOTION(params, s0, jnp.array([0]), key=KEY)  # "forward": T3 + T5, +1.4 N along X_B
    np.testing.assert_allclose(s1.sliders.state[0, 3], 1.4 / 4.436 * 0.5, rtol=1e-6)
    np.testing.assert_allclose(s1.sliders.state[0, 4:], 0.0, atol=1e-12)
    np.testing.assert_allclose(ev.valve_open_fraction[0], [0, 0, 1, 0, 1, 0, 0, 0])


def test_shape_errors():
    params = quiet(2)
    s0 = state_of(params, [[1.0, 1.0, 0, 0, 0, 0], [2.0, 2.0, 0, 0, 0, 0]])
    with pytest.raises(ValueError, match="magnitude_n"):
        step(params, s0, jnp.zeros((3, 8)), key=KEY)
    with pytest.raises(ValueError, match="edge_mode"):
        default_world_params(2, edge_mode="wall")
    with pytest.raises(ValueError, match="unknown world parameter"):
        default_world_params(2, no_such_field=1.0)
    with pytest.raises(ValueError, match="leading agent axis"):
        default_world_params(3, slider=agent_slider_params(default_params(), 2))


def test_step_wrench_through_allocation():
    params = quiet(2, trace_substeps=False)
    s0 = state_of(params, [[1.0, 1.0, 0.0, 0, 0, 0], [3.0, 3.0, 0.0, 0, 0, 0]])
    wrench = jnp.array([[0.7, 0.0, 0.0], [100.0, 0.0, 0.0]])
    s1, ev = jax.jit(step_wrench)(params, s0, wrench, key=KEY)
    assert not bool(ev.saturated[0]) and bool(ev.saturated[1])
    assert float(s1.sliders.state[0, 3]) > 0.0 and float(s1.sliders.state[1, 3]) > float(s1.sliders.state[0, 3])


def test_average_actuation_matches_slider_and_has_gradients():
    from formation.params import Timing

    timing = Timing(actuation="average")
    one = default_params(F64, timing=timing)
    params = quiet(1, slider=one, trace_substeps=False)
    s0 = state_of(params, [[2.0, 2.0, 0.4, 0.05, -0.02, 0.01]])
    command = jnp.array([[0.7, 0.2, 0.0, 0.35, 0.1, 0.0, 0.6, 0.05]], F64)
    s1, ev = STEP(params, s0, command, key=KEY)
    ref, ref_trace = slider_mod.control_step(one, jax.tree.map(lambda x: x[0], s0.sliders), command[0])
    np.testing.assert_allclose(s1.sliders.state[0], ref.state, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ev.thrust_mean_n[0] * 0.5, ref_trace.impulse_n_s, rtol=1e-12)
    np.testing.assert_allclose(ev.valve_open_fraction[0], command[0] / 0.7, rtol=1e-12)
    grad = jax.grad(lambda c: jnp.sum(STEP(params, s0, c, key=KEY)[0].sliders.state[:, 3:]))(command)
    assert np.all(np.isfinite(grad)) and np.any(np.abs(grad) > 0)
