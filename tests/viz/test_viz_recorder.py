"""Recordings written to disk and read back with ``rerun.chunk.RrdReader``."""

import dataclasses

import numpy as np
import pytest

from formation.viz import VizTrajectory, open_recording, read_recording, record, record_arrays
from formation.viz.layers import ARROW_LENGTH_M, MIN_ARROW_FRACTION

TOL = 1e-5  # float32 storage of positions in the recording


def expected_arrows(meta, state, duty, *, full_length=False):
    """Nozzle positions and exhaust vectors of the firing thrusters, by hand."""
    x, y, th = state[:3]
    c, s = np.cos(th), np.sin(th)
    firing = np.nonzero(duty > 0)[0]
    pos = meta.thruster_position_m[firing]
    ang = meta.nozzle_angle_rad[firing] + th
    origins = np.stack([x + c * pos[:, 0] - s * pos[:, 1], y + s * pos[:, 0] + c * pos[:, 1]], axis=-1)
    frac = np.ones(len(firing)) if full_length else MIN_ARROW_FRACTION + (1 - MIN_ARROW_FRACTION) * duty[firing]
    vectors = ARROW_LENGTH_M * frac[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    return origins, vectors


def test_entities_and_blueprint(recorded):
    meta, tr, rec = recorded
    assert rec.application_id == "formation" and rec.recording_id == "ring"
    assert rec.has_blueprint
    expected = {"table", "table/edges", "table/links", "events", "table/task/zones", "table/task/slots", "table/task/ports"}
    for name in meta.agent_names:
        expected |= {f"table/sliders/{name}/{p}" for p in ("body", "centre", "heading", "trail", "thrusters")}
        expected |= {f"plots/{k}/{name}" for k in ("pressure_bar", "air_used_g", "speed_m_s", "yaw_rate_deg_s")}
        expected.add(f"plots/distance_to_slot_m/{name}")
    expected.add("plots/formation_error_m")
    assert expected <= rec.entity_paths
    outline = rec.static["table/edges"]["LineStrips2D:strips"].rows[0][0]
    np.testing.assert_allclose(outline[[0, 2]], [[0.0, 0.0], [4.0, 4.0]])
    labels = rec.static["table/sliders/s1/centre"]["Points2D:labels"].rows[0]
    assert labels == ["s1"]


def test_time_points(recorded):
    meta, tr, rec = recorded
    T = tr.n_times
    t = tr.time_s
    for name in meta.agent_names:
        np.testing.assert_allclose(rec.series(f"table/sliders/{name}/body", "Ellipses2D:centers").times, t)
        assert len(rec.series(f"table/sliders/{name}/trail", "LineStrips2D:strips").rows) == T
        assert len(rec.series(f"plots/pressure_bar/{name}", "Scalars:scalars").rows) == T
        # One row per control step, plus the row that clears the last step's arrows.
        thr = rec.series(f"table/sliders/{name}/thrusters", "Arrows2D:origins")
        np.testing.assert_allclose(thr.times, t)
        assert len(thr.rows[-1]) == 0
    body = rec.series("table/sliders/s2/body", "Ellipses2D:centers")
    np.testing.assert_allclose(body.rows[7][0], tr.states[7, 2, :2], atol=TOL)
    pressure = rec.series("plots/pressure_bar/s0", "Scalars:scalars")
    np.testing.assert_allclose(np.concatenate(pressure.rows), tr.pressure_bar[:, 0])


def test_firing_thrusters_at_a_known_step(recorded):
    meta, tr, rec = recorded
    k, a = 5, 1
    duty = tr.valve_open[k, :, a].mean(axis=0)
    assert (duty > 0).any(), "fixture should fire at this step"
    origins, vectors = expected_arrows(meta, tr.states[k, a], duty)
    got_o = rec.series("table/sliders/s1/thrusters", "Arrows2D:origins").latest_at(tr.time_s[k])
    got_v = rec.series("table/sliders/s1/thrusters", "Arrows2D:vectors").latest_at(tr.time_s[k])
    np.testing.assert_allclose(got_o, origins, atol=TOL)
    np.testing.assert_allclose(got_v, vectors, atol=TOL)


def test_events_and_phase_changes(recorded):
    meta, tr, rec = recorded
    log = rec.series("events", "TextLog:text")
    texts = [r[0] for r in log.rows]
    assert texts[0] == "phase: gather (start)"
    change = tr.time_s[np.argmax(tr.phase == 1)]
    assert ("phase: ring begins") in texts
    np.testing.assert_allclose(log.times[texts.index("phase: ring begins")], change)
    i = texts.index("collision: s0 - s1, 0.12 m/s")
    np.testing.assert_allclose(log.times[i], tr.time_s[tr.n_times // 2])
    levels = [r[0] for r in rec.series("events", "TextLog:level").rows]
    assert levels[i] == "WARN"
    # Slots appear with the ring phase and stay while it lasts.
    slots = rec.series("table/task/slots", "Boxes2D:centers")
    assert len(slots.latest_at(0.0)) == 0
    assert len(slots.latest_at(change)) == tr.n_agents


def test_lost_slider_is_no_longer_drawn(tmp_path, ring):
    meta, tr = ring
    lost = np.zeros((tr.n_times, tr.n_agents), bool)
    lost[12:, 2] = True
    tr = dataclasses.replace(tr, lost=lost)
    rec = read_recording(record(tr, meta, path=tmp_path / "lost.rrd"))
    body = rec.series("table/sliders/s2/body", "Ellipses2D:centers")
    assert [len(r) for r in body.rows] == [1] * 12 + [0] * (tr.n_times - 12)
    thr = rec.series("table/sliders/s2/thrusters", "Arrows2D:origins")
    assert all(len(r) == 0 for r in thr.rows[12:])


def test_several_runs_under_separate_roots(tmp_path, ring):
    meta, tr = ring
    rec = read_recording(record({"run_0000": tr, "run_0007": tr}, meta, path=tmp_path / "two.rrd"))
    for root in ("run_0000", "run_0007"):
        assert f"{root}/table/sliders/s0/body" in rec.entity_paths
        assert f"{root}/events" in rec.entity_paths
    assert "table/sliders/s0/body" not in rec.entity_paths


def test_substep_mode_draws_every_valve_transition(tmp_path, ring):
    meta, tr = ring
    rec = read_recording(record(tr, meta, path=tmp_path / "sub.rrd", thrusters="substep"))
    thr_o = rec.series("table/sliders/s0/thrusters", "Arrows2D:origins")
    thr_v = rec.series("table/sliders/s0/thrusters", "Arrows2D:vectors")
    k = 5
    open0 = tr.valve_open[k, 0, 0]  # first substep of step k: the step's own pose
    got = thr_o.latest_at(tr.time_s[k])
    origins, vectors = expected_arrows(meta, tr.states[k, 0], open0.astype(float), full_length=True)
    np.testing.assert_allclose(got, origins, atol=TOL)
    np.testing.assert_allclose(thr_v.latest_at(tr.time_s[k]), vectors, atol=TOL)
    # Rows only where something fires or just stopped firing, plus the closing row.
    counts = tr.valve_open[:, :, 0].reshape(-1, meta.n_thrusters).sum(axis=1)
    prev = np.concatenate([[1], counts[:-1]])
    assert len(thr_o.rows) == int(((counts > 0) | (prev > 0)).sum()) + 1


def test_duty_alone_draws_the_same_arrows(tmp_path, ring):
    meta, tr = ring
    duty_only = dataclasses.replace(tr, valve_open=None, valve_fraction=tr.valve_open.mean(axis=1))
    a = read_recording(record(tr, meta, path=tmp_path / "a.rrd"))
    b = read_recording(record(duty_only, meta, path=tmp_path / "b.rrd"))
    sa = a.series("table/sliders/s2/thrusters", "Arrows2D:vectors")
    sb = b.series("table/sliders/s2/thrusters", "Arrows2D:vectors")
    assert len(sa.rows) == len(sb.rows)
    for ra, rb in zip(sa.rows, sb.rows):
        np.testing.assert_allclose(ra, rb, atol=TOL)
    with pytest.raises(ValueError, match="substep"):
        record(duty_only, meta, path=tmp_path / "c.rrd", thrusters="substep")


def test_record_arrays_into_an_open_stream(tmp_path, ring):
    meta, tr = ring
    path = tmp_path / "arrays.rrd"
    rec = open_recording(path=path, recording_id="arrays")
    record_arrays(rec, meta, tr.time_s, tr.states, valve_open=tr.valve_open, root="mine")
    rec.flush()
    rec.disconnect()
    got = read_recording(path)
    assert not got.has_blueprint
    assert "mine/table/sliders/s0/thrusters" in got.entity_paths
    assert "mine/plots/pressure_bar/s0" not in got.entity_paths  # no pressure given


def test_input_errors(tmp_path, ring):
    meta, tr = ring
    with pytest.raises(ValueError, match="path"):
        record(tr, meta)
    with pytest.raises(ValueError, match="agents"):
        record(VizTrajectory(time_s=tr.time_s, states=tr.states[:, :2]), meta, path=tmp_path / "x.rrd")
    with pytest.raises(ValueError, match="increasing"):
        VizTrajectory(time_s=tr.time_s[::-1], states=tr.states)


def test_spawn_without_a_display_warns_and_keeps_the_file(tmp_path, ring, monkeypatch):
    from formation.viz.recorder import ViewerWarning, display_available

    for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    assert not display_available()
    meta, tr = ring
    with pytest.warns(ViewerWarning, match="no display"):
        path = record(tr, meta, path=tmp_path / "spawned.rrd", spawn=True, recording_id="ring")
    assert read_recording(path).recording_id == "ring"
    assert [p.name for p in tmp_path.iterdir()] == ["spawned.rrd"]  # no temporary file left
    with pytest.raises(ValueError, match="no display"):
        record(tr, meta, spawn=True)


def test_recording_into_a_missing_directory_is_refused(tmp_path, ring):
    meta, tr = ring
    with pytest.raises(FileNotFoundError, match="does not exist"):
        record(tr, meta, path=tmp_path / "nope" / "x.rrd")
    assert list(tmp_path.iterdir()) == []
