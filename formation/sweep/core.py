"""Run a sweep: chunks -> backend -> atomic parts -> final Parquet -> summary.

Promises:

* :func:`run_sweep` checks the scenario and every ``--vary`` *before* any run
  starts (a bad name or distribution is a ``ValueError`` naming it).
* Finished chunks are saved as they arrive (``formation.sweep.store``); an
  interrupted sweep (Ctrl-C, crash, kill) loses no finished chunk, and
  ``resume=True`` runs only the missing run ids, ending with the same file
  and the same summary as an uninterrupted sweep.
* The result rows are identical whatever the chunk size and the backend.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

import formation
from formation.sweep import store
from formation.sweep.backends import check_backend, make_backend
from formation.sweep.runner import prepare, record_runs
from formation.sweep.spec import SweepSpec
from formation.sweep.stats import Summary, summarize


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` returns.

    Attributes:
        path: the results file.
        columns: its columns (name -> ``(N,)`` array), in run order.
        summary: the statistics printed by ``formation sweep``.
        wall_s: wall time of this call, s.
        runs_computed: runs this call flew (fewer than ``N`` on resume).
        trajectories_path: the trajectories file, if any were recorded.
    """

    path: Path
    columns: dict[str, np.ndarray]
    summary: Summary
    wall_s: float
    runs_computed: int
    trajectories_path: Path | None = None


def manifest_for(spec: SweepSpec, trajectories: tuple[int, ...] = ()) -> dict:
    """The manifest (and file metadata) of a sweep."""
    return {
        "format": 1,
        "formation_version": formation.__version__,
        "scenario_name": spec.scenario_name,
        "scenario_text": spec.scenario_text,
        "scenario_sha256": store.sha256_text(spec.scenario_text),
        "args": {**spec.identity(), "trajectories": list(trajectories)},
    }


def title_for(spec_or_meta) -> str:
    if isinstance(spec_or_meta, SweepSpec):
        name, runs, seed = spec_or_meta.scenario_name, spec_or_meta.n_runs, spec_or_meta.seed
    else:
        import json

        args = json.loads(spec_or_meta.get("sweep", "{}"))
        name, runs, seed = spec_or_meta.get("scenario_name", "?"), args.get("runs", "?"), args.get("seed", "?")
    return f"sweep of {name}: {runs} runs, seed {seed}"


def run_sweep(
    spec: SweepSpec,
    out: str | os.PathLike,
    *,
    backend: str = "local",
    address: str | None = None,
    num_cpus: int | None = None,
    resume: bool = False,
    trajectories: tuple[int, ...] = (),
    progress: bool = True,
    interrupt_after: int | None = None,
) -> SweepResult:
    """Fly ``spec.n_runs`` dispersed runs and write them to ``out``.

    Args:
        spec: the sweep.
        out: results file (Parquet); its parts go to ``<out>.parts/``.
        backend: ``"local"`` or ``"ray"``.
        address: Ray cluster address (``None``: start a local Ray).
        num_cpus: CPUs of a local Ray.
        resume: continue the interrupted sweep in ``<out>.parts/``.
        trajectories: run ids whose trajectories are recorded to
            ``<stem>.trajectories.parquet`` (re-flown after the sweep with the
            same keys, so they are the same runs).
        progress: show a tqdm bar on stderr.
        interrupt_after: testing hook: raise ``KeyboardInterrupt`` after this
            many chunks are saved (simulates Ctrl-C).

    Returns:
        A :class:`SweepResult`.

    Raises:
        ValueError: a bad scenario, ``--vary``, or ``--resume`` mismatch.
        KeyboardInterrupt: interrupted; the finished chunks stay in the parts.
    """
    t0 = time.perf_counter()
    prepare(spec)  # validate scenario + overrides before anything starts
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    check_backend(backend, address)
    manifest = manifest_for(spec, trajectories)
    parts = store.Parts.open(out, manifest, resume=resume)
    done = parts.done_ids()
    todo = np.setdiff1d(np.arange(spec.n_runs), done)
    chunks = spec.chunks(todo)
    run, close = make_backend(backend, address=address, num_cpus=num_cpus) if chunks else (None, lambda: None)
    bar = None
    saved = 0
    try:
        if chunks:
            from tqdm.auto import tqdm

            bar = tqdm(total=spec.n_runs, initial=int(done.size), unit="run", desc=spec.scenario_name,
                       disable=not progress, file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
            for start, stop, columns in run(spec, chunks):
                parts.write(start, stop, columns)
                saved += 1
                bar.update(stop - start)
                if interrupt_after is not None and saved >= interrupt_after:
                    raise KeyboardInterrupt
            bar.close()
        parts.assemble(spec.n_runs)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        n_done = int(parts.done_ids().size) if parts.dir.exists() else 0
        print(f"interrupted: {n_done} of {spec.n_runs} runs are saved in {parts.dir}; "
              "run the same command with --resume to finish", file=sys.stderr)
        raise
    finally:
        close()
    columns, _ = store.read_results(out)  # the rows as stored
    traj_path = None
    if trajectories:
        traj_path = store.trajectories_path(out)
        record_runs(spec, trajectories, traj_path, store.metadata(manifest))
    runs_computed = int(todo.size)
    return SweepResult(out, columns, summarize(columns, title_for(spec)), time.perf_counter() - t0,
                       runs_computed, traj_path)
