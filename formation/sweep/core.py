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
import shutil
import sys
import time
from pathlib import Path

import numpy as np

import formation
from formation.progress import Status, status_line
from formation.sweep import store
from formation.sweep.backends import check_backend, local_threads, make_backend
from formation.sweep.runner import get_runner, prepare, record_runs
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
        compile_s: time spent compiling before the first run flew, s (with
            Ray: until the first chunk arrived).
        fly_s: time spent flying the runs after the compile, s (not the
            re-flown trajectory runs).
    """

    path: Path
    columns: dict[str, np.ndarray]
    summary: Summary
    wall_s: float
    runs_computed: int
    trajectories_path: Path | None = None
    compile_s: float = 0.0
    fly_s: float = 0.0

    def timing_line(self) -> str:
        """``"1000 runs flown in 12.0 s (83.3 runs/s) after a 70.1 s compile"``."""
        if not self.runs_computed:
            return "no runs left to fly"
        rate = self.runs_computed / self.fly_s if self.fly_s > 0 else float("nan")
        # Fixed-point rate: ``.3g`` would print 1.22e+03 for a fast sweep.
        return (f"{self.runs_computed} runs flown in {self.fly_s:.1f} s ({rate:.1f} runs/s) "
                f"after a {self.compile_s:.1f} s compile")


def manifest_for(spec: SweepSpec, trajectories: tuple[int, ...] = ()) -> dict:
    """The manifest (and file metadata) of a sweep."""
    return {
        "format": 2,  # 2: part checksums in "parts"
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
    connect_timeout_s: float | None = None,
    threads: int | None = None,
) -> SweepResult:
    """Fly ``spec.n_runs`` dispersed runs and write them to ``out``.

    Args:
        spec: the sweep.
        out: results file (Parquet); its parts go to ``<out>.parts/``. Its
            directory must exist.
        backend: ``"local"`` or ``"ray"``.
        address: Ray cluster address (``None``: start a local Ray).
        num_cpus: CPUs of a local Ray.
        resume: continue the interrupted sweep in ``<out>.parts/`` (its parts
            are checked against their checksums first; bad ones are re-flown).
        trajectories: run ids whose trajectories are recorded to
            ``<stem>.trajectories.parquet`` (re-flown after the sweep with the
            same keys, so they are the same runs).
        progress: status lines (compile, Ray start) and a tqdm bar on stderr.
        interrupt_after: testing hook: raise ``KeyboardInterrupt`` after this
            many chunks are saved (simulates Ctrl-C).
        connect_timeout_s: how long to wait for the Ray cluster at ``address``.
        threads: chunks the local backend flies at once (default
            ``FORMATION_SWEEP_THREADS``, else the usable CPUs, at most 4);
            the rows are the same for any count.

    Returns:
        A :class:`SweepResult`.

    Raises:
        ValueError: a bad scenario, ``--vary``, ``out``, or ``--resume`` mismatch.
        KeyboardInterrupt: interrupted; the finished chunks stay in the parts.
    """
    t0 = time.perf_counter()
    prepare(spec)  # validate scenario + overrides before anything starts
    out = store.check_out(out)
    check_backend(backend, address, connect_timeout_s)
    if backend == "local":
        local_threads(threads)  # a bad FORMATION_SWEEP_THREADS fails before any run
    manifest = manifest_for(spec, trajectories)
    parts = store.Parts.open(out, manifest, resume=resume)
    if resume:
        for note in parts.verify():
            print(note, file=sys.stderr)
    done = parts.done_ids()
    todo = np.setdiff1d(np.arange(spec.n_runs), done)
    chunks = spec.chunks(todo)
    close = lambda: None  # noqa: E731
    bar = waiting = None
    saved = 0
    compile_s = 0.0
    t_fly = time.perf_counter()
    try:
        if chunks:
            from tqdm.auto import tqdm

            if backend == "local":
                with status_line(f"{spec.scenario_name}: compiling the batched rollout "
                                 f"({spec.batch_size} runs per chunk)", enabled=progress) as st:
                    get_runner(spec).compile()
                compile_s = st.elapsed or 0.0
                run, close = make_backend(backend, threads=threads)
            else:
                # The workers compile on their first chunk: say so until it arrives.
                waiting = Status(f"{spec.scenario_name}: starting Ray; the workers compile, then fly",
                                 enabled=progress).start()
                run, close = make_backend(backend, address=address, num_cpus=num_cpus,
                                          connect_timeout_s=connect_timeout_s)
            t_fly = time.perf_counter()
            for start, stop, columns in run(spec, chunks):
                parts.write(start, stop, columns)
                saved += 1
                if bar is None:
                    if waiting is not None:  # Ray: the first chunk carried the compile
                        compile_s = waiting.stop()
                        t_fly = time.perf_counter()
                    # The bar (and its ETA) starts after the compile.
                    bar = tqdm(total=spec.n_runs, initial=int(spec.n_runs - todo.size), unit="run",
                               desc=spec.scenario_name, disable=not progress, file=sys.stderr,
                               dynamic_ncols=True, smoothing=0.1)
                bar.update(stop - start)
                if interrupt_after is not None and saved >= interrupt_after:
                    raise KeyboardInterrupt
            bar.close()
        fly_s = time.perf_counter() - t_fly
        parts.assemble(spec.n_runs)
    except BaseException as exc:
        if bar is not None:
            bar.close()
        n_done = int(parts.done_ids().size) if parts.dir.exists() else 0
        if parts.dir.exists() and not n_done:
            shutil.rmtree(parts.dir)  # nothing finished: leave nothing behind
        elif isinstance(exc, KeyboardInterrupt):
            print(f"interrupted: {n_done} of {spec.n_runs} runs are saved in {parts.dir}; "
                  "run the same command with --resume to finish", file=sys.stderr)
        raise
    finally:
        if waiting is not None:
            waiting.stop(ok=False)
        close()
    columns, _ = store.read_results(out)  # the rows as stored
    traj_path = None
    if trajectories:
        traj_path = store.trajectories_path(out)
        with status_line(f"re-flying and storing the trajectories of {len(trajectories)} runs", enabled=progress):
            record_runs(spec, trajectories, traj_path, store.metadata(manifest))
    return SweepResult(out, columns, summarize(columns, title_for(spec)), time.perf_counter() - t0,
                       int(todo.size), traj_path, compile_s=compile_s, fly_s=fly_s if chunks else 0.0)
