"""Recording rollouts and sweep runs: ``record_rollout`` and ``formation view``."""

import jax
import numpy as np
import pytest

from formation.viz import read_recording

PAIR = """
format = 1
name = "viz_pair_v1"
duration_s = 4.0
[[agents]]
name = "a"
position_m = [1.5, 2.0]
controller = "pose_pd"
[[agents]]
name = "b"
position_m = ["uniform(2.4, 2.6)", 2.0]
controller = "pose_pd"
[[phases]]
name = "pair"
task = "formation"
reference = "centre"
centre_m = [2.0, 2.0]
offsets_m = { a = [-0.3, 0.0], b = [0.3, 0.0] }
rms_limit_m = 0.01
hold_s = 1.0
"""
SEED = 7
N_RUNS = 4
FLOWN = 3  # runs the fixture flies; `view` re-flies as many (one compiled shape)
# Air used from the tank pressure (float64 air model) against the world's own
# float32 sum: agreement to float32 rounding of a few grams.
AIR_RTOL = 1e-3
AIR_ATOL_KG = 1e-6


@pytest.fixture(scope="module")
def sweep_files(tmp_path_factory):
    """A results file (as ``formation sweep`` writes it) of four runs of a small
    two-slider scenario, and the stored trajectories of the first three."""
    from formation.sweep import SweepSpec
    from formation.sweep.core import manifest_for
    from formation.sweep.runner import ChunkRunner, trajectory_columns
    from formation.sweep.store import atomic_write_table, columns_to_table, metadata, trajectories_path

    tmp = tmp_path_factory.mktemp("sweep")
    results = tmp / "pair.parquet"
    # x64 as the test session has it (a runner flips the global flag to match
    # its spec); the source as `formation view` names it, so that the view
    # re-uses this compile instead of making its own.
    spec = SweepSpec(scenario_text=PAIR, scenario_name="viz_pair_v1", n_runs=N_RUNS, seed=SEED,
                     x64=bool(jax.config.jax_enable_x64), scenario_source=f"{results} (stored scenario)")
    runner = ChunkRunner(spec)
    ids = np.arange(FLOWN)
    out = runner.run_ids(ids, record=True)
    meta = metadata(manifest_for(spec))
    success = np.array([True, False, False, True])  # pretend: runs 1 and 2 failed
    atomic_write_table(columns_to_table({"run_id": np.arange(N_RUNS), "success": success}, meta), results)
    atomic_write_table(columns_to_table(trajectory_columns(runner.scenario, ids, out), meta), trajectories_path(results))
    return runner.scenario, out, results


def steps_flown(out, run: int) -> int:
    """Recorded steps of a run up to its end (the rollout records the whole duration)."""
    return int(np.searchsorted(out["traj/time_s"][run], out["end_time_s"][run] + 1e-4, side="right"))


def test_record_rollout_single_and_several(tmp_path, sweep_files):
    from formation.viz import record_rollout

    scenario, out, _ = sweep_files
    one = read_recording(record_rollout(out, scenario, path=tmp_path / "one.rrd", runs=[1]))
    assert "table/sliders/a/body" in one.entity_paths
    K = steps_flown(out, 1)
    body = one.series("table/sliders/b/body", "Ellipses2D:centers")
    assert len(body.rows) == K + 1  # the recording ends with the run
    assert body.times[-1] == pytest.approx(float(out["end_time_s"][1]), abs=1e-4)
    np.testing.assert_allclose(body.rows[-1][0], out["traj/state"][1, K - 1, 1, :2], atol=1e-6)
    np.testing.assert_allclose(body.rows[0][0], out["traj/initial_state"][1, 1, :2], atol=1e-6)
    slots = one.series("table/task/slots", "Boxes2D:centers")
    np.testing.assert_allclose(slots.rows[0], [[1.7, 2.0], [2.3, 2.0]], atol=1e-6)
    assert "plots/pair.rms_error_m" in one.entity_paths
    texts = [r[0] for r in one.series("events", "TextLog:text").rows]
    assert texts[0] == "phase: pair (formation) begins"
    assert texts[-1].startswith(("success:", "failure:"))
    many = read_recording(record_rollout(out, scenario, path=tmp_path / "many.rrd", run_ids=[10, 11, 12]))
    assert {"run_0010/events", "run_0011/events", "run_0012/events"} <= many.entity_paths


def test_view_refiles_runs_by_seed(tmp_path, sweep_files):
    from formation.cli import main

    scenario, out, results = sweep_files
    rrd = tmp_path / "view.rrd"
    assert main(["view", str(results), "--runs", "0,2-3", "--out", str(rrd)]) == 0
    rec = read_recording(rrd)
    assert rec.has_blueprint
    assert "run_0000/table/sliders/a/body" in rec.entity_paths
    assert "run_0002/table/sliders/b/body" in rec.entity_paths
    assert "run_0003/events" in rec.entity_paths
    assert not any(e.startswith("run_0001") for e in rec.entity_paths)
    # Re-flown from fold_in(PRNGKey(seed), i): the same runs as the sweep.
    final = rec.series("run_0002/table/sliders/b/body", "Ellipses2D:centers").rows[-1][0]
    np.testing.assert_allclose(final, out["traj/state"][2, steps_flown(out, 2) - 1, 1, :2], atol=1e-6)
    # The recording id is the runs': the same view gives the same id.
    assert rec.recording_id == "viz_pair_v1-seed7-run0,2,3"


def test_view_failed_and_stored(tmp_path, sweep_files, capsys):
    from formation.cli import main

    scenario, out, results = sweep_files
    rrd = tmp_path / "stored.rrd"
    assert main(["view", str(results), "--failed", "1", "--stored", "--out", str(rrd)]) == 0
    assert "runs 1 (failure)" in capsys.readouterr().out
    rec = read_recording(rrd)
    body = rec.series("table/sliders/a/body", "Ellipses2D:centers")  # one run: top level
    K = steps_flown(out, 1)
    np.testing.assert_allclose(body.rows[-1][0], out["traj/state"][1, K - 1, 0, :2], atol=1e-6)
    thr = rec.series("table/sliders/a/thrusters", "Arrows2D:origins")
    fired = out["traj/valve_open_fraction"][1, :K, 0] > 0
    assert [len(r) for r in thr.rows[:-1]] == list(fired.sum(axis=1))
    assert main(["view", str(results), "--runs", "9", "--out", str(rrd)]) == 2  # outside 0..3


def test_recording_agrees_with_the_results(tmp_path, sweep_files):
    """Air used at the recording's end is the results' air_used_kg; no event
    after the run's end; the recording id is (scenario, seed, run)."""
    from formation.viz import record_rollout
    from formation.viz.adapters import trajectory_from_rollout

    scenario, out, _ = sweep_files
    for run in range(FLOWN):
        tr = trajectory_from_rollout(out, scenario, run)
        np.testing.assert_allclose(tr.air_used_kg[-1], out["air_used_kg"][run], rtol=AIR_RTOL, atol=AIR_ATOL_KG)
        assert all(e.time_s <= float(out["end_time_s"][run]) + 1e-4 for e in tr.events)
    # A run that ended early (as a docking does): the recording stops there.
    early = {k: np.array(v) for k, v in out.items()}
    early["end_time_s"][0] = early["traj/time_s"][0, 3]
    tr = trajectory_from_rollout(early, scenario, 0)
    assert tr.time_s[-1] == pytest.approx(float(early["end_time_s"][0])) and len(tr.time_s) == 4 + 1
    assert all(e.time_s <= tr.time_s[-1] + 1e-4 for e in tr.events)
    assert any(e.kind in ("success", "failure") and e.time_s == pytest.approx(tr.time_s[-1]) for e in tr.events)
    rec = read_recording(record_rollout(early, scenario, path=tmp_path / "r.rrd", runs=[0], recording_id="x-seed7-run0"))
    assert rec.recording_id == "x-seed7-run0"
    assert len(rec.series("table/sliders/a/body", "Ellipses2D:centers").rows) == 4 + 1


def test_recording_id_is_scenario_seed_and_runs():
    from formation.viz.runs import run_recording_id

    assert run_recording_id("docking_v1", 0, 5) == "docking_v1-seed0-run5"
    assert run_recording_id("docking_v1", 3, np.array([0, 5, 9])) == "docking_v1-seed3-run0,5,9"
