"""Sweeps with the real rollout on the bundled goto_v1: determinism across
chunk sizes and backends, interruption and resume, the summary, the report."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from formation.cli import main
from formation.sweep import read_results, run_sweep
from formation.sweep.stats import format_summary, summarize
from formation.sweep.store import parts_dir, sha256_text

from sweep_case import N_RUNS, POLICY, SCENARIO, VARY, spec

REPO = Path(__file__).resolve().parents[2]


def assert_same_rows(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        same = np.array_equal(x, y, equal_nan=x.dtype.kind == "f")
        assert same, f"column {k} differs"


def test_reference_rows(reference):
    cols = reference.columns
    assert np.array_equal(cols["run_id"], np.arange(N_RUNS))
    assert set(cols["seed"]) == {7}
    # The dispersed values are stored per run and lie in their supports.
    p = cols["param.agents.s1.pressure_bar"]
    assert p.min() >= 5.5 and p.max() <= 30 and np.unique(p).size == N_RUNS
    m = cols["param.agents.s1.mass_kg"]
    assert np.all(np.abs(m - 4.436) <= 3 * 0.05 + 1e-6)
    # Mixed outcomes: low tanks ground, full enough ones reach the goal.
    ok = cols["success"]
    assert 0 < ok.sum() < N_RUNS
    assert np.all(np.isfinite(cols["time_to_success_s"][ok])) and np.all(np.isnan(cols["time_to_success_s"][~ok]))
    assert np.all(cols["failure_reason"][ok] == "") and np.all(cols["failure_reason"][~ok] != "")
    assert np.all(cols["air_used_kg.s1"] > 0)


def test_file_metadata(reference):
    meta = pq.read_schema(reference.path).metadata
    text = (REPO / "scenarios" / f"{SCENARIO}.toml").read_text()
    assert meta[b"formation.scenario"].decode() == text
    assert meta[b"formation.scenario_sha256"].decode() == sha256_text(text)
    import formation

    assert meta[b"formation.version"].decode() == formation.__version__
    args = json.loads(meta[b"formation.sweep"])
    assert args["runs"] == N_RUNS and args["seed"] == 7 and args["vary"] == list(VARY) and args["policy"] == POLICY
    assert not parts_dir(reference.path).exists()


@pytest.mark.parametrize("threads", [1, 3])
def test_chunk_size_does_not_change_rows(reference, tmp_path, threads):
    # 22 runs in chunks of 8, 8 and 6 (the last padded to 8), flown one at a
    # time or all three at once from threads (the same compiled batch of 8).
    s = spec(chunk_size=8)
    assert s.batch_size == 8 and s.chunks(np.arange(N_RUNS))[-1] == (16, 22)
    res = run_sweep(s, tmp_path / "c8.parquet", progress=False, threads=threads)
    assert_same_rows(reference.columns, res.columns)


def test_local_threads(monkeypatch):
    from formation.sweep.backends import MAX_LOCAL_THREADS, THREADS_ENV, local_threads, usable_cpus

    monkeypatch.delenv(THREADS_ENV, raising=False)
    assert local_threads() == min(usable_cpus(), MAX_LOCAL_THREADS) >= 1
    assert local_threads(1) == 1 and local_threads(6) == 6
    monkeypatch.setenv(THREADS_ENV, "1")
    assert local_threads() == 1 and local_threads(2) == 2  # the argument wins
    for bad in ("0", "two"):
        monkeypatch.setenv(THREADS_ENV, bad)
        with pytest.raises(ValueError, match=THREADS_ENV):
            local_threads()


def test_summary_rate_is_the_rows_mean(reference):
    cols, _ = read_results(reference.path)
    overall = reference.summary.rates[-1]
    assert overall.name == "overall" and overall.n == N_RUNS
    assert overall.rate == pytest.approx(np.mean(cols["success"]), abs=0)
    phase = reference.summary.rates[0]
    assert phase.rate == np.mean(cols["phase.goto.success"])
    assert reference.summary.groundings == cols["groundings"].sum()


def test_interrupt_then_resume(reference, tmp_path):
    out = tmp_path / "r.parquet"
    # One chunk at a time, so the two saved are the first two: from threads the
    # chunks finish in any order (chunks 0 and 2 were saved in one run).
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec(chunk_size=8), out, progress=False, interrupt_after=2, threads=1)
    parts = parts_dir(out)
    names = sorted(p.name for p in parts.glob("runs_*"))
    assert not out.exists() and names == ["runs_00000000_00000008.parquet", "runs_00000008_00000016.parquet"]
    # Without --resume the parts are not silently overwritten.
    with pytest.raises(ValueError, match="--resume"):
        run_sweep(spec(chunk_size=8), out, progress=False)
    # A different sweep may not resume them.
    with pytest.raises(ValueError, match="seed: interrupted sweep had 7, now 8"):
        run_sweep(spec(chunk_size=8, seed=8), out, progress=False, resume=True)
    changed = spec(chunk_size=8)
    import dataclasses

    changed = dataclasses.replace(changed, scenario_text=changed.scenario_text + "\n# edited\n")
    with pytest.raises(ValueError, match="scenario sha256"):
        run_sweep(changed, out, progress=False, resume=True)
    # A truncated part and a valid part with an edited value are both caught
    # by their checksums before anything flies, and flown again.
    first, second = (parts / n for n in names)
    first.write_bytes(first.read_bytes()[:100])
    table = pq.read_table(second)
    edited = table.set_column(table.column_names.index("success"), "success",
                              pa.array(~table.column("success").to_numpy(zero_copy_only=False)))
    pq.write_table(edited.replace_schema_metadata(table.schema.metadata), second)
    # Resume (with another chunk size: rows do not depend on it).
    res = run_sweep(spec(chunk_size=N_RUNS), out, progress=False, resume=True)
    assert res.runs_computed == N_RUNS
    assert_same_rows(reference.columns, res.columns)
    assert format_summary(res.summary) == format_summary(reference.summary)
    assert not parts.exists()


def test_resume_without_parts(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        run_sweep(spec(), tmp_path / "none.parquet", progress=False, resume=True)


KILL_AFTER_FIRST_PART = """
import os, signal, sys
from formation.sweep import store
write = store.Parts.write
def write_then_die(self, *a, **k):
    path = write(self, *a, **k)
    os.kill(os.getpid(), signal.SIGKILL)   # a hard crash right after a chunk is saved
store.Parts.write = write_then_die
from formation.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _cli_args(out, chunk):
    args = ["sweep", SCENARIO, "--runs", str(N_RUNS), "--seed", "7", "--policy", POLICY, "--chunk-size", str(chunk)]
    for v in VARY:
        args += ["--vary", v]
    return args + ["--out", str(out), "--quiet"]


def test_killed_process_resumes_to_the_same_file(reference, tmp_path, capsys):
    out = tmp_path / "k.parquet"
    env = dict(os.environ, JAX_ENABLE_X64="1")  # match this process (tests run with x64 on)
    proc = subprocess.run([sys.executable, "-c", KILL_AFTER_FIRST_PART, *_cli_args(out, 8)],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert not out.exists() and len(list(parts_dir(out).glob("runs_*.parquet"))) == 1
    assert not list(parts_dir(out).glob(".*tmp*"))  # no half-written file left under a final name
    rc = main(_cli_args(out, 8) + ["--resume"])
    printed = capsys.readouterr().out
    assert rc == 0
    cols, _ = read_results(out)
    assert_same_rows(reference.columns, cols)
    assert format_summary(reference.summary) in printed


def test_cli_summary_and_report(reference, tmp_path, capsys):
    out = tmp_path / "cli.parquet"
    assert main(_cli_args(out, N_RUNS)) == 0
    printed = capsys.readouterr().out
    cols, meta = read_results(out)
    assert_same_rows(reference.columns, cols)
    table = format_summary(summarize(cols, f"sweep of {SCENARIO}: {N_RUNS} runs, seed 7"))
    assert table in printed
    figs = tmp_path / "figs"
    assert main(["report", str(out), "--figures", str(figs)]) == 0
    report = capsys.readouterr().out
    assert table in report
    names = sorted(p.name for p in figs.glob("sweep_*.png"))
    assert names == ["sweep_air_used.png", "sweep_success_vs_params.png", "sweep_time_to_success.png"]


def test_report_errors(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing.parquet")]) == 2
    assert "no results file" in capsys.readouterr().err


def test_trajectories_file(reference, tmp_path):
    res = run_sweep(spec(), tmp_path / "t.parquet", progress=False, trajectories=(0, 5))
    assert_same_rows(reference.columns, res.columns)
    traj, meta = read_results_any(res.trajectories_path)
    assert meta[b"formation.scenario_sha256"] == pq.read_schema(res.path).metadata[b"formation.scenario_sha256"]
    assert sorted(set(traj["run_id"].tolist())) == [0, 5]
    for i in (0, 5):
        rows = traj["run_id"] == i
        first = rows & (traj["step"] == 0)
        # The recorded run is the sweep's run: same initial pressure and position.
        assert traj["pressure_bar"][first][0] == pytest.approx(res.columns["initial_pressure_bar.s1"][i], rel=1e-6)
        assert traj["x_m"][first][0] == pytest.approx(res.columns["param.agents.s1.position_m[0]"][i], rel=1e-6)
        assert rows.sum() == 60 + 1  # 30 s at 0.5 s, plus the initial state


def read_results_any(path):
    t = pq.read_table(path)
    return {k: t.column(k).to_numpy(zero_copy_only=False) for k in t.column_names}, t.schema.metadata


@pytest.mark.ray
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # Ray spawns its processes (fork + exec)
def test_ray_backend_gives_the_same_rows(reference, tmp_path):
    pytest.importorskip("ray")
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    try:
        res = run_sweep(spec(chunk_size=8), tmp_path / "ray.parquet", backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert_same_rows(reference.columns, res.columns)


def test_progress_says_compiling_then_runs(reference, tmp_path, capsys):
    """Without --quiet: a status line for the compile, then the bar (its ETA
    after the compile); the timing line keeps compile and flights apart."""
    args = [a for a in _cli_args(tmp_path / "p.parquet", N_RUNS) if a != "--quiet"]
    assert main(args + ["--trajectories", "0,5"]) == 0  # the recording shape test_trajectories_file compiles
    captured = capsys.readouterr()
    err = captured.err
    compiling = err.index("compiling the batched rollout")
    assert compiling < err.index(f"{N_RUNS}/{N_RUNS}")
    assert "re-flying and storing the trajectories of 2 runs" in err
    assert re.search(rf"{N_RUNS} runs flown in [\d.]+ s \([\d.]+ runs/s\) after a [\d.]+ s compile", captured.out)
