"""Monte Carlo sweeps of a scenario, on one machine or on Ray (``docs/sweeps.md``).

    spec = make_spec("docking_v1", runs=1000, seed=0, vary=("agents.*.pressure_bar=uniform(150,200)",))
    result = run_sweep(spec, "docking.parquet")          # backend="ray" for Ray
    print(format_summary(result.summary))
    columns, meta = read_results("docking.parquet")

Run ``i`` flies with ``fold_in(PRNGKey(seed), i)``: rows do not depend on the
chunk size or the backend. Chunks are saved atomically as they finish, so an
interrupted sweep resumes (``resume=True``) without losing finished work.
"""

from __future__ import annotations

from pathlib import Path

from formation.sweep.core import SweepResult, run_sweep
from formation.sweep.spec import DEFAULT_CHUNK_SIZE, SweepSpec, parse_ids, run_keys
from formation.sweep.stats import Summary, format_summary, summarize, wilson_interval
from formation.sweep.store import read_results
from formation.sweep.vary import parse_override
from formation.scenario import resolve
from formation.scenario.loader import read_text, shown_path


def make_spec(scenario: str | Path, *, runs: int, seed: int = 0, vary: tuple[str, ...] = (),
              policy: str | None = None, chunk_size: int | None = None) -> SweepSpec:
    """A :class:`SweepSpec` from a scenario path or bundled name.

    Reads the scenario's text (it is stored in the results file and shipped to
    Ray workers) and records whether JAX runs with x64 enabled.

    Raises:
        FileNotFoundError: no such scenario.
        ValueError: bad arguments (checked fully by :func:`run_sweep`).
    """
    import jax

    path = resolve(scenario)
    shown = shown_path(path)
    return SweepSpec(
        scenario_text=read_text(path, shown),
        scenario_name=path.stem,
        n_runs=runs,
        seed=seed,
        vary=tuple(vary),
        policy=policy,
        chunk_size=chunk_size,
        x64=bool(jax.config.jax_enable_x64),
        scenario_source=shown,
    )


__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "Summary",
    "SweepResult",
    "SweepSpec",
    "format_summary",
    "make_spec",
    "parse_ids",
    "parse_override",
    "read_results",
    "run_keys",
    "run_sweep",
    "summarize",
    "wilson_interval",
]
