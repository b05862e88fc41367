"""``formation sweep --record-run I --rerun FILE.rrd``: a rerun recording of one run.

Uses :func:`formation.viz.record_sweep_runs` (re-flies run ``I`` from its key,
so it is the same run as the sweep's row ``I``) when ``formation.viz`` and
rerun are importable; otherwise the recording is skipped with a message.
"""

from __future__ import annotations

from pathlib import Path

from formation.progress import status_line


def record_rerun(spec, run_id: int, path: str | Path, *, progress: bool = True) -> str:
    """Record run ``run_id`` of ``spec`` to ``path``; returns a line for the user.

    The run is re-flown with ``record=True`` (a compile of its own, a minute or
    more): a status line on stderr says so while it lasts.
    """
    try:
        from formation.viz import record_sweep_runs
    except ImportError as exc:
        return f"skipped the recording of run {run_id}: formation.viz is not importable ({exc})"
    with status_line(f"recording run {run_id}: compiling and re-flying it with its trajectory", enabled=progress):
        written = record_sweep_runs(spec, [run_id], path=path)
    return f"wrote {written or path} (rerun recording of run {run_id}; open with `rerun {written or path}`)"
