"""Docking latch: a welded pair flies on as one rigid body, conserving linear
and angular momentum, exchanging no impulses; the capture is no contact event."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from formation.world import broadphase, default_world_params, initial_world_state, latch, step  # noqa: E402

F64 = jnp.float64
R = 0.175
KEY = jax.random.key(0)
STEP = jax.jit(step)
CAPTURE = jax.jit(latch.capture, static_argnums=(2, 3, 4))
#: Momentum after the projections against before, float64 rounding of a few
#: hundred substeps of sums over three bodies (kg m/s, kg m^2/s).
MOMENTUM_ATOL = 1e-10
#: The welded pair's relative pose, m and rad, after 5 s.
RIGID_ATOL = 1e-9
#: A table stepped in a vmapped batch against alone: XLA fuses the two
#: programs differently, and contracts different products into fused
#: multiply-adds (float64, about 1e-17 seen; relative and absolute).
BATCH_RTOL = BATCH_ATOL = 1e-12


def world(rows, grounded=()):
    """Three quiet float64 sliders; rows are ``[x, y, theta, vx, vy, r]`` with
    inertial velocities."""
    wp = default_world_params(3, F64, thrust_noise_std=0.0)
    rows = np.asarray(rows, float)
    c, s = np.cos(rows[:, 2]), np.sin(rows[:, 2])
    st = rows.copy()
    st[:, 3], st[:, 4] = c * rows[:, 3] + s * rows[:, 4], -s * rows[:, 3] + c * rows[:, 4]
    ws = initial_world_state(wp, st, 200.0)
    g = np.zeros(3, bool)
    g[list(grounded)] = True
    return wp, ws.replace(sliders=ws.sliders.replace(grounded=jnp.asarray(g)))


def fly(wp, ws, steps):
    events = []
    for i in range(steps):
        ws, ev = STEP(wp, ws, jnp.zeros((3, 8), F64), key=jax.random.fold_in(KEY, i))
        events.append(ev)
    return ws, events


def momenta(wp, ws, idx=(0, 1)):
    """Linear momentum and angular momentum about the origin of agents ``idx``."""
    s = np.asarray(ws.sliders.state)[list(idx)]
    m = np.asarray(wp.slider.platform.mass_kg)[list(idx)]
    i = np.asarray(wp.slider.platform.inertia_kg_m2)[list(idx)]
    c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
    v = np.stack([c * s[:, 3] - sn * s[:, 4], sn * s[:, 3] + c * s[:, 4]], -1)
    p = (m[:, None] * v).sum(0)
    ang = (i * s[:, 5] + m * (s[:, 0] * v[:, 1] - s[:, 1] * v[:, 0])).sum()
    return p, ang


def relative_pose(ws, i=0, j=1):
    s = np.asarray(ws.sliders.state)
    d = s[i, :2] - s[j, :2]
    c, sn = np.cos(s[j, 2]), np.sin(s[j, 2])
    return np.array([c * d[0] + sn * d[1], -sn * d[0] + c * d[1], np.angle(np.exp(1j * (s[i, 2] - s[j, 2])))])


# The chaser (0) just touching the target (1)'s rear, moving and turning
# differently; slider 2 flies alone across the table.
ROWS = [
    [1.0, 2.0, 0.1, 0.05, 0.01, 0.02],
    [1.0 + 2 * R + 1e-4, 2.0, 0.2, -0.01, 0.03, -0.05],
    [3.0, 1.0, 0.0, 0.0, 0.05, 0.1],
]


def test_latched_pair_is_rigid_and_conserves_momentum():
    wp, ws = world(ROWS)
    _, ev = fly(wp, ws, 1)
    ws = CAPTURE(ws, ev[0], 0, 1, True)
    np.testing.assert_array_equal(ws.latch_root, [1, -1, -1])
    p0, l0 = momenta(wp, ws)
    pose0 = relative_pose(ws)
    free_ref, _ = fly(*world(ROWS), 10)
    ws, events = fly(wp, ws, 10)
    p1, l1 = momenta(wp, ws)
    np.testing.assert_allclose(p1, p0, atol=MOMENTUM_ATOL)
    np.testing.assert_allclose(l1, l0, atol=MOMENTUM_ATOL)
    np.testing.assert_allclose(relative_pose(ws), pose0, atol=RIGID_ATOL)
    s = np.asarray(ws.sliders.state)
    np.testing.assert_allclose(s[0, 5], s[1, 5], atol=1e-12)  # one yaw rate
    # No impulses, touches or events inside the weld; slider 2 is untouched.
    assert int(np.sum([np.asarray(e.collision_count) for e in events])) == 0
    assert not bool(ws.touching[0, 1])
    np.testing.assert_array_equal(ws.contact_event_count, [0, 0, 0])
    np.testing.assert_array_equal(ws.sliders.state[2], free_ref.sliders.state[2])


def test_capture_touch_is_no_contact_event():
    wp, ws = world([[1.0, 2.0, 0.0, 0.05, 0.0, 0.0], [1.0 + 2 * R + 1e-4, 2.0, 0.0, 0.0, 0.0, 0.0], ROWS[2]])
    ws, ev = fly(wp, ws, 1)
    assert int(ev[0].pair_contact_events[0, 1]) == 1
    np.testing.assert_array_equal(ws.contact_event_count, [1, 1, 0])
    for weld in (False, True):
        after = CAPTURE(ws, ev[0], 0, 1, weld)
        np.testing.assert_array_equal(after.contact_event_count, [0, 0, 0])
        np.testing.assert_array_equal(after.pair_contact_events, np.zeros((3, 3)))
        np.testing.assert_array_equal(after.latch_root, [1, -1, -1] if weld else [-1, -1, -1])


def test_grounded_member_holds_the_group():
    wp, ws = world(ROWS, grounded=(1,))
    _, ev = fly(wp, ws, 1)
    ws = CAPTURE(ws, ev[0], 0, 1, True)
    ws, _ = fly(wp, ws, 2)
    np.testing.assert_allclose(np.asarray(ws.sliders.state)[:2, 3:], 0.0, atol=1e-12)


#: Tables in the batch: enough that ``broadphase.when_any`` would compact
#: (the weld's gate does not: ``compact=False``, one trip over the whole batch).
N_TABLES = 2 * broadphase.COMPACT_MIN_BATCH
STEP_TABLES = jax.jit(jax.vmap(lambda p, s, c, k: step(p, s, c, key=k), in_axes=(None, 0, 0, 0)))


@pytest.mark.parametrize("n_latched", [0, 5], ids=["none-latched", "some-latched"])
def test_weld_under_a_large_vmap_matches_each_table_alone(n_latched):
    """A batch of tables, some with a latched pair: the vmapped step welds
    those (on the whole batch, the others unchanged) and equals stepping each
    table alone, to rounding."""
    wp, ws = world(ROWS)
    _, ev = fly(wp, ws, 1)
    welded = CAPTURE(ws, ev[0], 0, 1, True)
    latched = np.zeros(N_TABLES, bool)
    latched[np.random.default_rng(n_latched).choice(N_TABLES, n_latched, replace=False)] = True
    states = jax.tree.map(lambda w, f: jnp.asarray(np.where(latched.reshape((-1,) + (1,) * np.ndim(w)), w, f)), welded, ws)
    cmd = jnp.asarray(np.random.default_rng(1).uniform(0.0, 0.2, (N_TABLES, 3, 8)))
    keys = jax.random.split(KEY, N_TABLES)
    out, _ = STEP_TABLES(wp, states, cmd, keys)
    np.testing.assert_array_equal(np.asarray(out.latch_root)[:, 0], np.where(latched, 1, -1))
    for e in np.flatnonzero(latched).tolist() + [0, 1, N_TABLES - 1]:
        ref, _ = STEP(wp, jax.tree.map(lambda x: x[e], states), cmd[e], key=keys[e])
        np.testing.assert_allclose(out.sliders.state[e], ref.sliders.state, rtol=BATCH_RTOL, atol=BATCH_ATOL)
        np.testing.assert_array_equal(out.latch_root[e], ref.latch_root)
