"""Tasks on hand-made world states: metrics, success, failure codes, hold times."""

import jax

jax.config.update("jax_enable_x64", True)

import math

import jax.numpy as jnp
import numpy as np
import pytest

from formation.scenario import loads
from formation.errors import ScenarioError
from formation.tasks import TASKS, Failure, apply_captures
from formation.world import default_world_params, initial_world_state
from step_events import quiet

R = 0.175


def _events(a, collided=None):
    return quiet(a) if collided is None else quiet(a, collided_with=jnp.asarray(collided))


def _world(states, pressure=200.0):
    states = jnp.asarray(states, jnp.float64)
    wp = default_world_params(states.shape[0], jnp.float64)
    return wp, initial_world_state(wp, states, pressure)


def _phase(text_agents, phase):
    s = loads(f'name = "t_v1"\nduration_s = 10.0\n{text_agents}\n[[phases]]\n{phase}\n')
    return s.phases[0]


AGENTS4 = "\n".join(
    f'[[agents]]\nname = "{n}"\nposition_m = [{x}, {y}]' for n, x, y in (("a", 1, 1), ("b", 2, 1), ("c", 2, 2), ("d", 1, 2))
)
AGENTS2 = '[[agents]]\nname = "chaser"\nposition_m = [1.0, 2.0]\n[[agents]]\nname = "target"\nposition_m = [2.6, 2.0]'


def _run(ph, wp, ws, t=1.0, events=None, ts=None):
    task = TASKS[ph.task]
    ts = task.init(ph.criteria, wp, ws) if ts is None else ts
    return task.step(ph.criteria, ts, wp, ws, events or _events(wp.n_agents), jnp.asarray(t))


def test_registry():
    assert set(TASKS) >= {"rendezvous", "docking", "formation", "fly", "flight_time"}
    for name, t in TASKS.items():
        assert t.name == name and t.summary and t.metric_names


def test_rendezvous_success_needs_hold_and_fails_on_grounding():
    ph = _phase(AGENTS4, 'task = "rendezvous"\nradius_m = 0.45\nhold_s = 1.0')
    close = [[1.8, 1.8, 0, 0, 0, 0], [2.2, 1.8, 0, 0, 0, 0], [2.2, 2.2, 0, 0, 0, 0], [1.8, 2.2, 0, 0, 0, 0]]
    wp, ws = _world(close)
    ts, r = _run(ph, wp, ws)
    assert float(r.metrics["spread_m"]) == pytest.approx(0.2 * math.sqrt(2), rel=1e-6)
    assert not bool(r.success)  # held 0.5 s of 1.0 s
    ts, r = _run(ph, wp, ws, ts=ts)
    assert bool(r.success) and int(r.failure) == 0
    far = [[1.0, 1.0, 0, 0, 0, 0]] + close[1:]
    _, r = _run(ph, *_world(far))
    assert not bool(r.success)
    wp, ws = _world(close, pressure=jnp.asarray([200.0, 4.0, 200.0, 200.0]))
    _, r = _run(ph, wp, ws)
    assert int(r.failure) == Failure.GROUNDED
    assert r.reward.shape == (4,)


def _docking(tol_extra=""):
    return _phase(AGENTS2, f'task = "docking"\nchaser = "chaser"\ntarget = "target"\nchaser_port_deg = 0.0\ntarget_port_deg = 180.0\n{tol_extra}')


def _docked(dtheta_deg=0.0, lateral=0.0, speed=0.0):
    # Target at (2.6, 2) heading 0: its rear port at (2.425, 2), axis -X. The
    # chaser's front port meets it with the chaser centre at (2.25, 2).
    return [[2.6 - 2 * R, 2.0 + lateral, math.radians(dtheta_deg), speed, 0, 0], [2.6, 2.0, 0, 0, 0, 0]]


def test_docking_success_inside_tolerances():
    ph = _docking()
    wp, ws = _world(_docked(speed=0.02))
    _, r = _run(ph, wp, ws)
    assert bool(r.metrics["contact"]) and bool(r.success) and int(r.failure) == 0
    assert float(r.metrics["port_distance_m"]) < 1e-6


@pytest.mark.parametrize("case", ["angle", "speed", "lateral"])
def test_docking_contact_outside_tolerances_is_hard_dock(case):
    ph = _docking()
    kw = {"angle": dict(dtheta_deg=25.0), "speed": dict(speed=0.2), "lateral": dict(lateral=0.08)}[case]
    wp, ws = _world(_docked(**kw))
    _, r = _run(ph, wp, ws, events=_events(2, [[False, True], [True, False]]))
    assert not bool(r.success) and int(r.failure) == Failure.HARD_DOCK


def test_docking_far_is_neither():
    ph = _docking()
    wp, ws = _world([[1.0, 2.0, 0, 0, 0, 0], [2.6, 2.0, 0, 0, 0, 0]])
    _, r = _run(ph, wp, ws)
    assert not bool(r.success) and int(r.failure) == 0
    assert float(r.metrics["port_distance_m"]) == pytest.approx(2.6 - R - (1.0 + R), rel=1e-6)
    assert float(r.metrics["cone_angle_deg"]) == pytest.approx(0.0, abs=1e-4)


def test_docking_reference_is_docked_pose():
    ph = _docking()
    wp, ws = _world([[1.0, 2.0, 0, 0, 0, 0], [2.6, 2.0, 0, 0, 0, 0]])
    task = TASKS["docking"]
    ctx = task.reference(ph.criteria, task.init(ph.criteria, wp, ws), wp, ws, jnp.asarray(0.0))
    np.testing.assert_allclose(ctx.ref_pose[0], [2.6 - 2 * R, 2.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(ctx.ref_pose[1], [2.6, 2.0, 0.0], atol=1e-9)
    assert ctx.partner.tolist() == [1, 0]


def test_formation_rotating_slots_and_leader():
    offs = "offsets_m = { a = [-0.5, -0.5], b = [0.5, -0.5], c = [0.5, 0.5], d = [-0.5, 0.5] }"
    ph = _phase(AGENTS4, f'task = "formation"\ncentre_m = [2.0, 2.0]\nrotation_rate_deg_s = 90.0\n{offs}\nrms_limit_m = 0.01')
    # After 1 s the square has turned 90 deg: a's slot moved from (1.5, 1.5) to (2.5, 1.5).
    slots = [[2.5, 1.5], [2.5, 2.5], [1.5, 2.5], [1.5, 1.5]]
    wp, ws = _world([[x, y, 0, 0, 0, 0] for x, y in slots])
    _, r = _run(ph, wp, ws, t=1.0)
    assert float(r.metrics["rms_error_m"]) < 1e-9 and bool(r.success)
    _, r = _run(ph, wp, ws, t=0.0)
    assert float(r.metrics["rms_error_m"]) == pytest.approx(1.0, rel=1e-6)  # each 1 m from its slot
    ph = _phase(AGENTS2, 'task = "formation"\nreference = "leader"\nleader = "target"\noffsets_m = { chaser = [-1.0, 0.0] }\nrms_limit_m = 0.01')
    wp, ws = _world([[2.0, 3.0, math.pi / 2, 0, 0, 0], [2.0, 4.0 - R - 0.825, math.pi / 2, 0, 0, 0]])
    _, r = _run(ph, wp, ws)
    # Leader heading 90 deg: the chaser's slot is 1 m behind it, along -Y.
    assert float(r.metrics["rms_error_m"]) == pytest.approx(abs(3.0 - (4.0 - R - 0.825 - 1.0)), abs=1e-9)


def test_flight_time_window():
    ph = _phase('[[agents]]\nname = "s"\nposition_m = [2.0, 2.0]', 'task = "flight_time"\nmin_flight_s = 10.0\nmax_flight_s = 20.0')
    wp, ws = _world([[2.0, 2.0, 0, 0, 0, 0]], pressure=4.0)  # grounded
    _, r = _run(ph, wp, ws, t=5.0)
    assert int(r.failure) == Failure.GROUNDED
    _, r = _run(ph, wp, ws, t=15.0)
    assert bool(r.success) and int(r.failure) == 0
    wp, ws = _world([[2.0, 2.0, 0, 0, 0, 0]], pressure=100.0)
    _, r = _run(ph, wp, ws, t=25.0)
    assert int(r.failure) == Failure.TIMEOUT


def test_fly_forbids_edge_contact_when_asked():
    ph = _phase('[[agents]]\nname = "s"\nposition_m = [2.0, 2.0]', 'task = "fly"\nduration_s = 3.0\nallow_edge_contact = false')
    wp, ws = _world([[2.0, 2.0, 0, 0, 0, 0]])
    ev = _events(1).replace(edge_hit=jnp.asarray([True]))
    _, r = _run(ph, wp, ws, events=ev)
    assert int(r.failure) == Failure.EDGE_CONTACT
    _, r = _run(ph, wp, ws, t=3.0)
    assert bool(r.success)


def test_tasks_jit():
    ph = _docking()
    wp, ws = _world(_docked(speed=0.02))
    task = TASKS["docking"]
    f = jax.jit(lambda ws: task.step(ph.criteria, task.init(ph.criteria, wp, ws), wp, ws, _events(2), jnp.asarray(1.0)))
    _, r = f(ws)
    assert bool(r.success)


# ---------------------------------------------------------------- contact that counts

#: Port kinematics of hand-made states: float64 rounding.
PORT_ATOL = 1e-12


def _touch(a, pairs, impact=0.0, sep=None):
    """Events in which the pairs ``(i, j)`` began a touch at ``impact`` m/s
    (``sep``: the step's closest approach of every pair, default ``inf``)."""
    pe = np.zeros((a, a), np.int32)
    for i, j in pairs:
        pe[i, j] = pe[j, i] = 1
    ev = _events(a, pe > 0)
    sep = np.full((a, a), np.inf) if sep is None else np.asarray(sep, float)
    return ev.replace(
        pair_contact_events=jnp.asarray(pe),
        contact_event_count=jnp.asarray(pe.sum(1)),
        impact_speed_m_s=jnp.asarray(np.where(pe > 0, impact, 0.0)),
        min_separation_m=jnp.asarray(sep),
    )


def test_docking_port_speed_includes_rotation():
    # Docked, centres at rest, the target turning at 0.1 rad/s: its rear port
    # moves at 0.1 x 0.175 m/s across the port axis.
    rows = _docked()
    rows[1][5] = 0.1
    wp, ws = _world(rows)
    _, r = _run(_docking(), wp, ws)
    assert bool(r.success)  # the new checks are off by default
    np.testing.assert_allclose(float(r.metrics["speed_m_s"]), 0.0, atol=PORT_ATOL)
    np.testing.assert_allclose(float(r.metrics["port_speed_m_s"]), 0.1 * R, atol=PORT_ATOL)
    np.testing.assert_allclose(float(r.metrics["lateral_speed_m_s"]), 0.1 * R, atol=PORT_ATOL)
    np.testing.assert_allclose(float(r.metrics["rate_deg_s"]), math.degrees(0.1), atol=1e-9)
    for extra, ok in (
        ("port_speed_tol_m_s = 0.02", True),
        ("port_speed_tol_m_s = 0.01", False),
        ("lateral_speed_tol_m_s = 0.01", False),
        ("rate_tol_deg_s = 6.0", True),
        ("rate_tol_deg_s = 5.0", False),
    ):
        _, r = _run(_docking(extra), wp, ws)
        assert bool(r.success) == ok and int(r.failure) == (0 if ok else Failure.HARD_DOCK), extra


def test_contact_limits_fail_any_phase():
    fly = 'task = "fly"\nduration_s = 10.0\nagents = ["a", "b"]\n'
    wp, ws = _world([[1, 1, 0, 0, 0, 0], [2, 1, 0, 0, 0, 0], [2, 2, 0, 0, 0, 0], [1, 2, 0, 0, 0, 0]])
    touch_ab, touch_cd = _touch(4, [(0, 1)], impact=0.2), _touch(4, [(2, 3)], impact=0.2)
    plain = _phase(AGENTS4, fly)
    assert type(plain.criteria).__name__ == "FlyCriteria"  # no option: the task's own criteria
    assert int(_run(plain, wp, ws, events=touch_ab)[1].failure) == 0
    for option, events, code in (
        ("max_contact_events = 0", touch_ab, Failure.COLLISION),
        ("max_contact_events = 0", touch_cd, 0),  # not participants
        ("max_contact_events = 1", touch_ab, 0),
        ("max_impact_speed_m_s = 0.1", touch_ab, Failure.COLLISION),
        ("max_impact_speed_m_s = 0.3", touch_ab, 0),
        ("min_separation_m = 0.05", _touch(4, [], sep=np.where(np.eye(4), np.inf, 0.01)), Failure.COLLISION),
        ("min_separation_m = 0.005", _touch(4, [], sep=np.where(np.eye(4), np.inf, 0.01)), 0),
    ):
        ph = _phase(AGENTS4, fly + option)
        assert ph.criteria.agents == (0, 1)  # read through to the task's criteria
        assert int(_run(ph, wp, ws, events=events)[1].failure) == code, option
    # Counted over the phase: the second event of a one-event allowance fails it.
    ph = _phase(AGENTS4, fly + "max_contact_events = 1")
    ts, r = _run(ph, wp, ws, events=touch_ab)
    assert int(r.failure) == 0 and int(ts.events) == 1
    _, r = _run(ph, wp, ws, events=touch_ab, ts=ts)
    assert int(r.failure) == Failure.COLLISION


def test_docking_capture_is_not_a_collision():
    limits = "max_contact_events = 0\nmax_impact_speed_m_s = 0.01\nmin_separation_m = 0.1"
    wp, ws = _world(_docked(speed=0.02))
    _, r = _run(_docking(limits), wp, ws, events=_touch(2, [(0, 1)], impact=0.02, sep=[[np.inf, 0.0], [0.0, np.inf]]))
    assert bool(r.success) and int(r.failure) == 0
    # A touch that is no dock is the task's own failure (hard dock) first.
    wp, ws = _world(_docked(dtheta_deg=25.0))
    _, r = _run(_docking(limits), wp, ws, events=_touch(2, [(0, 1)], impact=0.02))
    assert int(r.failure) == Failure.HARD_DOCK


def test_capture_leaves_the_counts_and_latches():
    _, ws = _world(_docked(speed=0.02))
    ev = _touch(2, [(0, 1)], impact=0.02)
    ws = ws.replace(pair_contact_events=ev.pair_contact_events, contact_event_count=ev.contact_event_count)
    for latch in (False, True):
        ph = _docking(f"latch = {str(latch).lower()}")
        task = TASKS["docking"]
        out = apply_captures([task], [ph], ws, ev, jnp.asarray(0), jnp.asarray(True))
        np.testing.assert_array_equal(out.contact_event_count, [0, 0])
        np.testing.assert_array_equal(out.latch_root, [1, -1] if latch else [-1, -1])
        kept = apply_captures([task], [ph], ws, ev, jnp.asarray(0), jnp.asarray(False))  # no success: no capture
        np.testing.assert_array_equal(kept.contact_event_count, [1, 1])


@pytest.mark.parametrize(
    "field, value", [("max_contact_events", "-1"), ("max_impact_speed_m_s", '"fast"'), ("latch", '"yes"'), ("rate_tol_deg_s", "0.0")]
)
def test_contact_options_bad_values_name_the_field(field, value):
    with pytest.raises(ScenarioError, match=field):
        _docking(f"{field} = {value}")
