"""What a sweep is: the scenario text, run count, seed, dispersions, policy.

Promises:

* :class:`SweepSpec` is small, frozen and picklable: it is what a Ray task
  receives, and with the run ids it fixes every number a chunk computes.
* Run ``i`` flies with key ``jax.random.fold_in(jax.random.PRNGKey(seed), i)``
  (:func:`run_keys`), so a run's result depends on ``(spec, i)`` only, never on
  the chunk it was in or the backend.
* :meth:`SweepSpec.identity` is what ``--resume`` compares: everything except
  the chunk size (chunks of any size give the same rows).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np

from formation.rollout import keys_of

#: Largest chunk (runs per compiled batch) when ``--chunk-size`` is not given.
DEFAULT_CHUNK_SIZE = 1024
#: Without ``--chunk-size`` a sweep is cut into about this many chunks, so its
#: progress bar moves, with chunks of at least :data:`MIN_AUTO_CHUNK` runs
#: (batches of 32 and 256 flew docking_v1 equally fast on the loaded 2-core
#: machine of docs/sweeps.md; 128 keeps a margin for an idle one).
PROGRESS_CHUNKS = 10
MIN_AUTO_CHUNK = 128


def auto_chunk_size(n_runs: int) -> int:
    """The chunk size of a sweep of ``n_runs`` when none is asked for."""
    return min(DEFAULT_CHUNK_SIZE, max(MIN_AUTO_CHUNK, math.ceil(n_runs / PROGRESS_CHUNKS)))


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A Monte Carlo sweep.

    Attributes:
        scenario_text: the scenario file's TOML text (shipped to workers).
        scenario_name: its name (file stem or bundled name).
        n_runs: number of runs ``N``; run ids are ``0 .. N-1``.
        seed: the sweep's seed.
        vary: ``--vary`` overrides, ``"NAME=DIST"`` strings, in order.
        policy: policy name overriding the scenario's (``None``: the scenario's).
        chunk_size: runs per chunk as asked (``None``: :func:`auto_chunk_size`);
            see :meth:`batch_size`.
        x64: whether JAX runs with 64-bit types enabled (workers match it).
        scenario_source: path the text came from, for error messages only.
    """

    scenario_text: str
    scenario_name: str
    n_runs: int
    seed: int = 0
    vary: tuple[str, ...] = ()
    policy: str | None = None
    chunk_size: int | None = None
    x64: bool = False
    scenario_source: str = "<string>"

    def __post_init__(self) -> None:
        if not (isinstance(self.n_runs, int) and self.n_runs >= 1):
            raise ValueError(f"--runs must be a positive integer, got {self.n_runs!r}")
        if self.chunk_size is not None and not (isinstance(self.chunk_size, int) and self.chunk_size >= 1):
            raise ValueError(f"--chunk-size must be a positive integer, got {self.chunk_size!r}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**32):
            raise ValueError(f"--seed must be an integer in [0, 2**32), got {self.seed!r}")

    @property
    def batch_size(self) -> int:
        """Runs per compiled batch: ``chunk_size`` evened out over the sweep.

        ``ceil(N / ceil(N / chunk_size))``, so that ``N = 10000`` with
        ``chunk_size = 1024`` gives ten chunks of 1000 rather than nine of 1024
        and one padded from 784. Every chunk is padded to this size, so one
        sweep compiles one shape.
        """
        chunk = auto_chunk_size(self.n_runs) if self.chunk_size is None else self.chunk_size
        n_chunks = math.ceil(self.n_runs / chunk)
        return math.ceil(self.n_runs / n_chunks)

    def identity(self) -> dict:
        """The arguments ``--resume`` must find unchanged (JSON-able)."""
        return {
            "scenario_name": self.scenario_name,
            "runs": self.n_runs,
            "seed": self.seed,
            "vary": list(self.vary),
            "policy": self.policy,
            "x64": self.x64,
        }

    def digest(self) -> str:
        """A hash of everything that shapes the compiled runner."""
        blob = json.dumps({**self.identity(), "text": self.scenario_text, "batch": self.batch_size}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()

    def chunks(self, todo_ids: np.ndarray) -> list[tuple[int, int]]:
        """Split run ids into contiguous ``[start, stop)`` chunks of at most ``batch_size``."""
        ids = np.unique(np.asarray(todo_ids, dtype=np.int64))
        out: list[tuple[int, int]] = []
        if ids.size == 0:
            return out
        breaks = np.flatnonzero(np.diff(ids) != 1) + 1
        for run in np.split(ids, breaks):
            a, b = int(run[0]), int(run[-1]) + 1
            for s in range(a, b, self.batch_size):
                out.append((s, min(s + self.batch_size, b)))
        return out


#: ``run_keys(seed, run_ids)``: the keys of those runs (one definition, in the rollout).
run_keys = keys_of


def parse_ids(text: str | None, n_runs: int) -> tuple[int, ...]:
    """Run ids from ``"0,3,10-12"`` (inclusive ranges), each in ``[0, n_runs)``."""
    if not text:
        return ()
    ids: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                if b < a:
                    raise ValueError
                ids.update(range(a, b + 1))
            else:
                ids.add(int(part))
        except ValueError:
            raise ValueError(f"--trajectories: {part!r} is not a run id or range like 3 or 10-12") from None
    bad = sorted(i for i in ids if not 0 <= i < n_runs)
    if bad:
        raise ValueError(f"--trajectories: run ids {bad[:5]} are outside 0..{n_runs - 1}")
    return tuple(sorted(ids))
