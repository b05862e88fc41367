"""The real world (``formation.world``): a scripted collision recorded and read back."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation import world
from formation.viz import read_recording, record
from formation.viz.adapters import events_from_steps, meta_from_world, trajectory_from_steps

N_STEPS = 10


@pytest.fixture(scope="module")
def collision_run():
    """Two sliders 2 m apart flying head-on at 0.2 m/s each; ``a`` fires T3
    (forward) at full thrust for the first two steps."""
    params = world.default_world_params(2, trace_substeps=True, thrust_noise_std=0.0)
    s0 = np.array([[1.0, 2.0, 0.0, 0.2, 0.0, 0.0], [3.0, 2.0, np.pi, 0.2, 0.0, 0.0]])
    start = world.initial_world_state(params, s0, 200.0)
    step = jax.jit(world.step)
    fire = jnp.zeros((2, 8)).at[0, 2].set(0.7)
    state, out = start, []
    for k in range(N_STEPS):
        state, ev = step(params, state, fire if k < 2 else jnp.zeros((2, 8)), key=jax.random.PRNGKey(k))
        out.append((state, ev))
    return params, start, out


def test_collision_is_logged_when_it_happens(tmp_path, collision_run):
    params, start, out = collision_run
    tr = trajectory_from_steps(start, out, params, agent_names=["a", "b"])
    contact = np.stack([np.asarray(ev.collided_with) for _, ev in out])
    first = int(np.argmax(contact[:, 0, 1]))
    assert contact[first, 0, 1], "the scripted sliders should touch"
    rec = read_recording(record(tr, meta_from_world(params, ["a", "b"]), path=tmp_path / "c.rrd"))
    log = rec.series("events", "TextLog:text")
    collisions = [(t, r[0]) for t, r in zip(log.times, log.rows) if r[0].startswith("contact")]
    assert len(collisions) == 1  # one event per contact, not per step of contact
    t, text = collisions[0]
    impact = float(out[first][1].impact_speed_m_s[0, 1])
    assert impact > 0 and text == f"contact: a - b touch at {impact:.3f} m/s"
    # A labelled marker at the contact point, on the line of centres at a's rim.
    marker = rec.series("table/contacts", "Points2D:labels")
    np.testing.assert_allclose(marker.times, [t])
    assert marker.rows[0] == [f"{impact:.3f} m/s"]
    xy = np.asarray(rec.series("table/contacts", "Points2D:positions").rows[0], float).reshape(-1, 2)[0]
    after = tr.states[first + 1]
    d = after[1, :2] - after[0, :2]
    np.testing.assert_allclose(xy, after[0, :2] + 0.175 * d / np.linalg.norm(d), atol=1e-6)
    # Stamped at the end of the step in which the contact impulse happened.
    np.testing.assert_allclose(t, float(out[first][0].time_s))
    assert tr.states[first, 0, 0] < tr.states[first, 1, 0]  # approaching before it
    # After the bounce the centres move apart along X.
    vx = tr.states[first + 1 :, :, 3] * np.cos(tr.states[first + 1 :, :, 2])
    assert (vx[:, 0] < vx[:, 1]).all()


def test_firing_thruster_from_the_substep_trace(tmp_path, collision_run):
    params, start, out = collision_run
    tr = trajectory_from_steps(start, out, params, agent_names=["a", "b"])
    assert tr.valve_open.shape == (N_STEPS, 50, 2, 8)
    rec = read_recording(record(tr, meta_from_world(params, ["a", "b"]), path=tmp_path / "f.rrd"))
    vec = rec.series("table/sliders/a/thrusters", "Arrows2D:vectors")
    org = rec.series("table/sliders/a/thrusters", "Arrows2D:origins")
    assert [len(r) for r in vec.rows[:3]] == [1, 1, 0]  # T3 for two steps, then nothing
    # T3 at body (-0.195, -0.140), exhaust along -X_B (180 deg); alone, it
    # also turns the slider (torque +0.098 N m), so use the recorded heading.
    x, y, th = tr.states[1, 0, :3]
    c, s = np.cos(th), np.sin(th)
    np.testing.assert_allclose(org.rows[1][0], [x - 0.195 * c + 0.140 * s, y - 0.195 * s - 0.140 * c], atol=1e-5)
    direction = vec.rows[1][0] / np.linalg.norm(vec.rows[1][0])
    np.testing.assert_allclose(direction, [-c, -s], atol=1e-5)
    assert all(len(r) == 0 for r in rec.series("table/sliders/b/thrusters", "Arrows2D:vectors").rows)
    # Air used and pressure plotted from the world state.
    used = np.concatenate(rec.series("plots/air_used_g/a", "Scalars:scalars").rows)
    assert used[0] == 0 and np.all(np.diff(used) > 0)


def test_edge_grounding_and_loss_events():
    t = np.array([0.5, 1.0, 1.5])
    edge = np.array([[True, False], [True, False], [False, True]])
    grounded = np.array([[False, False], [False, True], [False, False]])
    lost = np.zeros((3, 2), bool)
    lost[2, 0] = True
    items = events_from_steps(t, ["a", "b"], edge_hit=edge, newly_grounded=grounded, newly_lost=lost)
    got = [(e.time_s, e.kind, e.text.split()[0]) for e in items]
    assert got == [(0.5, "edge", "a"), (1.0, "grounded", "b"), (1.5, "edge", "b"), (1.5, "lost", "a")]


def test_latch_is_an_event_with_a_marker(tmp_path):
    # Step 1 welds a to b (the world's latch_root), after a touch at 0.02 m/s.
    t = np.array([0.5, 1.0, 1.5])
    states = np.zeros((3, 2, 6))
    states[:, 0, 0], states[:, 1, 0] = 1.0, 1.35
    root = np.array([[-1, -1], [1, -1], [1, -1]])
    contact = np.zeros((3, 2, 2), int)
    contact[1, 0, 1] = contact[1, 1, 0] = 1
    speed = np.where(contact > 0, 0.02, 0.0)
    items = events_from_steps(
        t, ["a", "b"], contact_events=contact, impact_speed_m_s=speed, states_after=states, latch_root=root
    )
    latch = [e for e in items if e.kind == "latch"]
    assert len(latch) == 1 and latch[0].time_s == 1.0 and latch[0].text.startswith("a latched at 0.020 m/s to b")
    np.testing.assert_allclose(latch[0].position_m, (1.175, 0.0))
    touch = [e for e in items if e.kind == "contact"]
    assert len(touch) == 1 and touch[0].label == "0.020 m/s"
