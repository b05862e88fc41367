"""Contact that counts: touches that begin are events (a sustained push is one),
their approach speed, the closest approach of every pair, and edge touches."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from formation.world import default_world_params, initial_world_state, step  # noqa: E402

F64 = jnp.float64
R = 0.175
KEY = jax.random.key(0)
STEP = jax.jit(step)
#: A substep's approach speed is the flight substep's velocity: exact with no
#: thrust or tilt (float64 rounding of the normal).
IMPACT_ATOL_M_S = 1e-9
#: Closest approach sampled once per 10 ms substep at 0.3 m/s relative speed:
#: at most (v dt / 2)^2 / (2 d) = 3e-6 m above the true one.
SEPARATION_ATOL_M = 1e-5
#: A sustained push on a tilted table resolves an impulse in most substeps;
#: 2 s of it must give far more than this many.
MIN_SUSTAINED_IMPULSES = 50


def world(rows, grounded=(), **kw):
    """Four quiet float64 sliders (one static configuration for the file);
    rows are ``[x, y, vx, vy]`` with heading 0, so body = inertial."""
    wp = default_world_params(4, F64, thrust_noise_std=0.0, **kw)
    rows = np.asarray(rows, float)
    st = np.zeros((4, 6))
    st[:, :2], st[:, 3:5] = rows[:, :2], rows[:, 2:]
    ws = initial_world_state(wp, st, 200.0)
    g = np.zeros(4, bool)
    g[list(grounded)] = True
    return wp, ws.replace(sliders=ws.sliders.replace(grounded=jnp.asarray(g)))


def fly(wp, ws, steps):
    events = []
    for i in range(steps):
        ws, ev = STEP(wp, ws, jnp.zeros((4, 8), F64), key=jax.random.fold_in(KEY, i))
        events.append(ev)
    return ws, events


def test_sustained_push_is_one_event():
    # Tilted downhill along +X: slider 0 rests against grounded slider 1 and
    # slider 2 against the right bumper; gravity pushes both for 2 s.
    wp, ws = world(
        [[1.0, 1.0, 0, 0], [1.0 + 2 * R, 1.0, 0, 0], [4.0 - R, 3.0, 0, 0], [2.0, 3.0, 0, 0]],
        grounded=(1, 3),
        tilt_rad=0.01,
        tilt_azimuth_rad=0.0,
    )
    ws, events = fly(wp, ws, 4)
    assert int(ws.collision_count[0]) > MIN_SUSTAINED_IMPULSES  # the old count: per impulse
    np.testing.assert_array_equal(ws.pair_contact_events[0, 1], 1)
    np.testing.assert_array_equal(ws.contact_event_count, [1, 1, 0, 0])
    assert bool(ws.touching[0, 1]) and bool(ws.touching[1, 0])
    assert int(ws.edge_hit_count[2]) > MIN_SUSTAINED_IMPULSES
    np.testing.assert_array_equal(ws.edge_event_count, [0, 0, 1, 0])
    assert bool(ws.edge_touching[2])
    # The events of the steps add up to the state's (the first step has them all).
    np.testing.assert_array_equal(sum(np.asarray(e.pair_contact_events) for e in events), ws.pair_contact_events)
    np.testing.assert_array_equal(events[0].contact_event_count, [1, 1, 0, 0])
    np.testing.assert_array_equal(sum(np.asarray(e.contact_event_count) for e in events[1:]), 0)


def test_impact_speed_and_minimum_separation():
    # Pair (0, 1) head on at 0.3 m/s relative, 5 cm apart; pair (2, 3) passes
    # with its centres 2 R + 1 cm apart across the line of motion.
    miss = 0.01
    wp, ws = world(
        [[1.0, 1.0, 0.2, 0.0], [1.4, 1.0, -0.1, 0.0], [1.0, 3.0, 0.2, 0.0], [1.6, 3.0 + 2 * R + miss, -0.1, 0.0]],
    )
    before = np.asarray(ws.min_separation_m)
    np.testing.assert_allclose(before[0, 1], 0.4 - 2 * R, atol=1e-12)
    assert np.isinf(before[0, 0])
    ws, events = fly(wp, ws, 6)
    np.testing.assert_array_equal(ws.pair_contact_events, np.array([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]))
    np.testing.assert_allclose(ws.peak_impact_m_s[0, 1], 0.3, atol=IMPACT_ATOL_M_S)
    np.testing.assert_allclose(ws.peak_impact_m_s[1, 0], 0.3, atol=IMPACT_ATOL_M_S)
    np.testing.assert_allclose(ws.peak_impact_m_s[2, 3], 0.0, atol=0.0)
    np.testing.assert_allclose(ws.min_separation_m[0, 1], 0.0, atol=0.0)
    np.testing.assert_allclose(ws.min_separation_m[2, 3], miss, atol=SEPARATION_ATOL_M)
    assert float(ws.min_separation_m[2, 3]) >= miss - 1e-12  # sampling only ever overestimates
    assert np.all(np.isinf(np.diag(ws.min_separation_m)))
    step_min = np.min([np.asarray(e.min_separation_m) for e in events], axis=0)
    np.testing.assert_array_equal(np.minimum(step_min, before), ws.min_separation_m)
    # The bounce (restitution 0.5) separates them: the touch ended.
    assert not bool(ws.touching[0, 1])
    began = [int(e.pair_contact_events[0, 1]) for e in events]
    assert sum(began) == 1
    k = began.index(1)
    np.testing.assert_allclose(events[k].impact_speed_m_s[0, 1], 0.3, atol=IMPACT_ATOL_M_S)
