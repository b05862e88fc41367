"""Reference paths (``formation.tasks.paths``) and the formation task's leader
paths: the reference is consistent (velocity and acceleration are the time
derivatives of position and velocity), continuous, starts at the start pose
and holds the last point at rest when done; ``rotation_deg`` acts once in
leader mode; bad path fields name the field."""

import jax

jax.config.update("jax_enable_x64", True)

import math

import jax.numpy as jnp
import numpy as np
import pytest

from formation.errors import Where
from formation.scenario import ScenarioError, loads
from formation.tasks import TASKS, paths
from formation.world import default_world_params, initial_world_state

#: Float64 agreement of autodiff derivatives and closed forms.
TOL = 1e-9
TABLE = (4.0, 4.0)
#: A line, a quarter arc to the left, a line back, at a mean speed and with durations.
SEGMENTS = [
    {"to_m": [2.0, 1.0], "duration_s": 10.0},
    {"arc_deg": 90.0, "radius_m": 0.5, "speed_m_s": 0.05},
    {"to_m": [1.0, 2.0], "duration_s": 8.0},
]
START = jnp.asarray([1.0, 1.0, 0.3])


def _path(heading="fixed", segments=SEGMENTS):
    return paths.parse_path(Where("p.toml", "phases[0].path"), segments, heading, TABLE)


def test_geometry_and_timing():
    p = _path("along")
    arc_s = 0.5 * math.pi / 2 / 0.05  # length / mean speed
    total = 10.0 + arc_s + 8.0
    assert float(paths.total_duration(p, START)) == pytest.approx(total, abs=TOL)
    pos, vel, acc, heading, rate, _ = paths.evaluate(p, START, 0.0)
    np.testing.assert_allclose(pos, START[:2], atol=TOL)  # starts where the start pose is
    np.testing.assert_allclose(heading, START[2], atol=TOL)
    pos, vel, *_ = paths.evaluate(p, START, 10.0)
    np.testing.assert_allclose(pos, [2.0, 1.0], atol=TOL)
    np.testing.assert_allclose(vel, 0.0, atol=TOL)  # at rest at each waypoint
    # The arc continues along +X (the first leg's direction), turning left about (2, 1.5).
    pos, _, _, heading, _, _ = paths.evaluate(p, START, 10.0 + arc_s)
    np.testing.assert_allclose(pos, [2.5, 1.5], atol=TOL)
    assert float(heading) == pytest.approx(0.3 + math.pi / 2, abs=TOL)  # "along": turned with the arc
    _, _, _, heading, _, _ = paths.evaluate(_path("fixed"), START, 10.0 + arc_s)
    assert float(heading) == pytest.approx(0.3, abs=TOL)
    # Done: holds the last point at rest, for ever (no jump back).
    for t in (total, total + 1.0, total + 100.0):
        pos, vel, acc, heading, rate, alpha = paths.evaluate(p, START, t)
        np.testing.assert_allclose(pos, [1.0, 2.0], atol=TOL)
        np.testing.assert_allclose(np.concatenate([vel, acc, [rate, alpha]]), 0.0, atol=TOL)
    # The mean speed is the given one, the peak 15/8 of it.
    mid = paths.evaluate(p, START, 10.0 + arc_s / 2)[1]
    assert float(jnp.linalg.norm(mid)) == pytest.approx(paths.PEAK_TO_MEAN_SPEED * 0.05, rel=1e-9)


def test_velocity_and_acceleration_are_the_derivatives():
    p = _path("along")
    total = float(paths.total_duration(p, START))
    f = jax.jit(lambda t: paths.evaluate(p, START, t))
    d = jax.jit(jax.jacfwd(lambda t: paths.evaluate(p, START, t)))
    for t in np.linspace(0.01, total - 0.01, 37):
        pos, vel, acc, heading, rate, alpha = f(t)
        dpos, dvel, _, dheading, drate, _ = d(jnp.asarray(t))
        np.testing.assert_allclose(dpos, vel, atol=TOL)
        np.testing.assert_allclose(dvel, acc, atol=TOL)
        np.testing.assert_allclose(dheading, rate, atol=TOL)
        np.testing.assert_allclose(drate, alpha, atol=TOL)


def test_reference_is_continuous_across_segment_ends():
    p = _path("along")
    ends = [float(it["t1"]) for it in paths._plan(p, START)]
    eps = 1e-7
    for t in ends:
        before, after = paths.evaluate(p, START, t - eps), paths.evaluate(p, START, t + eps)
        for b, a in zip(before, after):
            np.testing.assert_allclose(b, a, atol=1e-5)


# --- the formation task: leader mode --------------------------------------------------

AGENTS = '[[agents]]\nname = "lead"\nposition_m = [1.0, 1.0]\n[[agents]]\nname = "wing"\nposition_m = [1.0, 2.0]'


def _phase(fields):
    s = loads(f'name = "t_v1"\nduration_s = 100.0\n{AGENTS}\n[[phases]]\ntask = "formation"\n{fields}\n', source="t.toml")
    return s.phases[0]


def _world(states):
    states = jnp.asarray(states, jnp.float64)
    wp = default_world_params(states.shape[0], jnp.float64)
    return wp, initial_world_state(wp, states, 200.0)


def test_rotation_applies_once_in_leader_mode():
    ph = _phase('reference = "leader"\nleader = "lead"\ncentre_m = [2.0, 2.0]\nrotation_deg = 30.0\n'
                'offsets_m = { wing = [-1.0, 0.0] }\nrms_limit_m = 0.01')
    task = TASKS["formation"]
    # The leader exactly on its reference (heading 30 deg): the wing's slot is 1 m
    # behind it along the leader's axis, rotated by 30 deg, not 60.
    rot = math.radians(30.0)
    slot = np.asarray([2.0 - math.cos(rot), 2.0 - math.sin(rot)])
    wp, ws = _world([[2.0, 2.0, rot, 0, 0, 0], [slot[0], slot[1], rot, 0, 0, 0]])
    ts = task.init(ph.criteria, wp, ws)
    ctx = task.reference(ph.criteria, ts, wp, ws, jnp.asarray(0.0))
    np.testing.assert_allclose(ctx.ref_pose[0], [2.0, 2.0, rot], atol=TOL)  # the leader's own reference
    np.testing.assert_allclose(ctx.ref_pose[1, :2], slot, atol=TOL)
    _, out = task.step(ph.criteria, ts, wp, ws, None, jnp.asarray(0.0))
    assert float(out.metrics["rms_error_m"]) < TOL


def test_leader_path_starts_at_the_leader_and_success_waits_for_its_end():
    path = '[[phases.path]]\nto_m = [2.0, 1.5]\nduration_s = 20.0\n'
    ph = _phase('reference = "leader"\nleader = "lead"\noffsets_m = { wing = [0.0, 1.0] }\nrms_limit_m = 0.05\n' + path)
    task = TASKS["formation"]
    start = [1.2, 1.1, 0.4]
    wp, ws = _world([start + [0, 0, 0], [1.2 - math.sin(0.4), 1.1 + math.cos(0.4), 0.4, 0, 0, 0]])
    ts = task.init(ph.criteria, wp, ws)
    np.testing.assert_allclose(ts.start_pose, start, atol=TOL)
    ctx = task.reference(ph.criteria, ts, wp, ws, jnp.asarray(0.0))
    np.testing.assert_allclose(ctx.ref_pose[0], start, atol=TOL)  # no jump at the start
    ctx = task.reference(ph.criteria, ts, wp, ws, jnp.asarray(50.0))
    np.testing.assert_allclose(ctx.ref_pose[0], [2.0, 1.5, 0.4], atol=TOL)  # holds the end
    np.testing.assert_allclose(ctx.ref_velocity[0], 0.0, atol=TOL)
    # The wing sits in its slot, but the path is not flown yet: no success before 20 s.
    _, out = task.step(ph.criteria, ts, wp, ws, None, jnp.asarray(10.0))
    assert float(out.metrics["rms_error_m"]) < TOL and not bool(out.success)
    _, out = task.step(ph.criteria, ts, wp, ws, None, jnp.asarray(20.0))
    assert bool(out.success)


def test_centre_path_moves_the_slots_with_consistent_acceleration():
    ph = _phase('centre_m = [1.5, 2.0]\nrotation_deg = 0.0\npath_heading = "along"\noffsets_m = { lead = [0.3, 0.0], wing = [-0.3, 0.0] }\n'
                'rms_limit_m = 0.05\n[[phases.path]]\narc_deg = 180.0\nradius_m = 0.5\nduration_s = 30.0')
    task = TASKS["formation"]
    wp, ws = _world([[1.8, 2.0, 0, 0, 0, 0], [1.2, 2.0, 0, 0, 0, 0]])
    ts = task.init(ph.criteria, wp, ws)

    def ref(t):
        ctx = task.reference(ph.criteria, ts, wp, ws, t)
        return ctx.ref_pose, ctx.ref_velocity, ctx.ref_accel

    dref = jax.jit(jax.jacfwd(ref))
    for t in (3.0, 11.0, 17.0, 29.0):
        pose, vel, acc = ref(jnp.asarray(t))
        dpose, dvel, _ = dref(jnp.asarray(t))
        np.testing.assert_allclose(dpose, vel, atol=TOL)
        np.testing.assert_allclose(dvel, acc, atol=TOL)
    pose, vel, _ = ref(jnp.asarray(40.0))
    # A half turn about (1.5, 2.5): the centre ends at (1.5, 3.0), the frame turned 180 deg.
    np.testing.assert_allclose(pose[:, :2], [[1.2, 3.0], [1.8, 3.0]], atol=TOL)
    np.testing.assert_allclose(vel, 0.0, atol=TOL)


@pytest.mark.parametrize(
    "fields, field, message",
    [
        ('[[phases.path]]\nto_m = [2.0, 2.0]\narc_deg = 90.0\nduration_s = 5.0', "phases[0].path[0]", "exactly one"),
        ('[[phases.path]]\nto_m = [2.0, 2.0]', "phases[0].path[0]", "duration_s and speed_m_s"),
        ('[[phases.path]]\narc_deg = 90.0\nspeed_m_s = 0.1', "phases[0].path[0].radius_m", "required"),
        ('[[phases.path]]\nto_m = [5.0, 2.0]\nspeed_m_s = 0.1', "phases[0].path[0].to_m[0] = 5.0", "must be <= 4"),
        ('velocity_m_s = [0.1, 0.0]\n[[phases.path]]\nto_m = [2.0, 2.0]\nspeed_m_s = 0.1', "phases[0].velocity_m_s", "not with a path"),
        ('path_heading = "along"', 'phases[0].path_heading = "along"', "only with a path"),
        ('path_heading = "sideways"\n[[phases.path]]\nto_m = [2.0, 2.0]\nspeed_m_s = 0.1', 'phases[0].path_heading = "sideways"', "fixed, along"),
    ],
)
def test_bad_path_fields_name_the_field(fields, field, message):
    with pytest.raises(ScenarioError) as exc:
        _phase('offsets_m = { lead = [0.3, 0.0], wing = [-0.3, 0.0] }\nrms_limit_m = 0.05\n' + fields)
    assert str(exc.value).startswith(f"t.toml: {field}") and message in str(exc.value), str(exc.value)


def test_leader_path_refuses_a_fixed_start():
    with pytest.raises(ScenarioError, match="starts at the leader's pose"):
        _phase('reference = "leader"\nleader = "lead"\ncentre_m = [2.0, 2.0]\noffsets_m = { wing = [0.0, 1.0] }\n'
               'rms_limit_m = 0.05\n[[phases.path]]\nto_m = [2.0, 2.0]\nspeed_m_s = 0.1')


def test_recorded_slots_follow_a_centre_path():
    """The recordings' slot drawing (formation.viz.task_geometry) flies the same path."""
    from formation.viz.task_geometry import task_geometry

    ph = _phase('centre_m = [1.5, 2.0]\npath_heading = "along"\noffsets_m = { lead = [0.3, 0.0], wing = [-0.3, 0.0] }\n'
                'rms_limit_m = 0.05\n[[phases.path]]\narc_deg = 90.0\nradius_m = 0.5\nduration_s = 10.0')
    wp, ws = _world([[1.8, 2.0, 0, 0, 0, 0], [1.2, 2.0, 0, 0, 0, 0]])
    t = np.arange(0.0, 12.0, 1.5)
    states = np.broadcast_to(np.asarray(ws.sliders.state), (len(t), 2, 6))
    _, slots, _, _ = task_geometry([ph], t, states, np.zeros(len(t), int), np.full(2, 0.175), ["lead", "wing"])
    ts = TASKS["formation"].init(ph.criteria, wp, ws)
    for k, tk in enumerate(t):
        ctx = TASKS["formation"].reference(ph.criteria, ts, wp, ws, jnp.asarray(tk))
        np.testing.assert_allclose(slots[k], np.asarray(ctx.ref_pose[:, :2]), atol=TOL)
