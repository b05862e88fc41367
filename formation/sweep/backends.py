"""Where chunks run: in this process (``local``) or as Ray tasks (``ray``).

Promises:

* A backend maps ``[start, stop)`` run ranges to result columns and yields
  each chunk *as it finishes* (Ray: in completion order), so the caller can
  save it at once.
* The columns of a chunk depend only on the :class:`~formation.sweep.spec.SweepSpec`
  and the run ids, never on the backend, the worker or the order.
* The local backend flies up to :func:`local_threads` chunks at once, each
  from its own thread on the one compiled executable (XLA:CPU runs a chunk's
  flight mostly on one of its pool's threads, so one chunk at a time leaves a
  second core idle). The rows do not change: each chunk is the same program
  on the same inputs. ``FORMATION_SWEEP_THREADS`` (or ``--threads``) sets
  the count; ``1`` flies one chunk at a time.
* Ray is optional. Without it, asking for it raises a ``ValueError`` that says
  ``pip install "formation[ray]"``.
* Joining a cluster (``--address host:port``) first checks that something
  answers at that address within ``connect_timeout_s`` (default
  :data:`CONNECT_TIMEOUT_S`), then gives ``ray.init`` the same time; either
  failing is a ``ValueError`` naming the address, never a hang. Each Ray worker process compiles the
  batched rollout once per sweep, or loads it from the executable store
  where the cache directory is shared (the runner is cached per process,
  see :func:`formation.sweep.runner.get_runner`).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from typing import Callable, Iterable, Iterator

import numpy as np

import formation
from formation.inputs import CONNECT_TIMEOUT_S, NO_CLUSTER, probe
from formation.sweep.runner import get_runner
from formation.sweep.spec import SweepSpec
from formation.world.pieces import usable_cpus

Columns = dict[str, np.ndarray]
ChunkResult = tuple[int, int, Columns]

BACKENDS = ("local", "ray")
RAY_MISSING = 'the ray backend needs Ray: pip install "formation[ray]"'
def _init_with_timeout(ray, timeout_s: float, **kwargs) -> None:
    """``ray.init(**kwargs)``, giving up after ``timeout_s`` (it can wait far longer)."""
    failure: list[BaseException] = []

    def target():
        try:
            ray.init(**kwargs)
        except BaseException as exc:  # noqa: BLE001  (handed to the caller)
            failure.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        raise ValueError(f"--address {kwargs.get('address')}: Ray did not connect within {timeout_s:g} s; "
                         f"{NO_CLUSTER} (or raise --connect-timeout)")
    if failure:
        exc = failure[0]
        if isinstance(exc, (ConnectionError, TimeoutError, RuntimeError)):
            raise ValueError(f"--address {kwargs.get('address')}: could not join the Ray cluster: "
                             f"{' '.join(str(exc).split())}") from None
        raise exc


#: Environment variable: chunks the local backend flies at once (``1``: one at a time).
THREADS_ENV = "FORMATION_SWEEP_THREADS"
#: Default cap on concurrent local chunks. Source: measured on 2 cores only
#: (docs/performance.md, "Monte Carlo"); kept low so that a many-core
#: machine does not hold many chunks' buffers at once.
MAX_LOCAL_THREADS = 4


def local_threads(threads: int | None = None) -> int:
    """How many chunks the local backend flies at once.

    ``threads`` (``--threads``) if given, else ``FORMATION_SWEEP_THREADS``, else
    the usable CPUs capped at :data:`MAX_LOCAL_THREADS`; never below 1.

    Raises:
        ValueError: ``FORMATION_SWEEP_THREADS`` is not a positive integer.
    """
    if threads is None:
        text = os.environ.get(THREADS_ENV, "").strip()
        if text:
            try:
                threads = int(text)
            except ValueError:
                threads = 0
            if threads < 1:
                raise ValueError(f"{THREADS_ENV}={text!r}: expected a positive integer")
    if threads is None:
        threads = min(usable_cpus(), MAX_LOCAL_THREADS)
    return max(1, int(threads))


def run_local(spec: SweepSpec, chunks: Iterable[tuple[int, int]], threads: int | None = None) -> Iterator[ChunkResult]:
    """Run the chunks in this process, up to :func:`local_threads` at once,
    yielding each as it finishes."""
    runner = get_runner(spec)
    pending = list(chunks)[::-1]
    n = min(local_threads(threads), len(pending))
    if n <= 1:
        while pending:
            start, stop = pending.pop()
            yield start, stop, runner(start, stop)
        return
    pool = ThreadPoolExecutor(n, thread_name_prefix="formation-sweep")
    in_flight: dict = {}
    try:
        while pending or in_flight:
            while pending and len(in_flight) < n:
                start, stop = pending.pop()
                in_flight[pool.submit(runner, start, stop)] = (start, stop)
            ready, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            for future in sorted(ready, key=in_flight.get):
                start, stop = in_flight.pop(future)
                yield start, stop, future.result()
    finally:
        for future in in_flight:
            future.cancel()
        pool.shutdown(wait=True)  # a running chunk cannot be stopped: at most n chunks' time


def _ray_chunk(spec: SweepSpec, start: int, stop: int) -> tuple[str, Columns]:
    """Body of the Ray task: the per-process cached runner on one chunk."""
    return formation.__version__, get_runner(spec)(start, stop)


class RayBackend:
    """Ray tasks, one per chunk, at most ``max_in_flight`` submitted at a time.

    Args:
        address: an existing cluster (``"auto"``, ``"ray://host:10001"``, ...);
            ``None`` starts a local Ray with ``num_cpus`` CPUs and no dashboard.
        num_cpus: CPUs of the local Ray (default: all of this machine's).
        cpus_per_task: Ray CPUs each chunk task reserves.
        connect_timeout_s: how long joining ``address`` may take, s.
    """

    def __init__(self, address: str | None = None, num_cpus: int | None = None, cpus_per_task: float = 1.0,
                 connect_timeout_s: float | None = None):
        timeout_s = CONNECT_TIMEOUT_S if connect_timeout_s is None else connect_timeout_s
        if address:
            probe(address, timeout_s)  # before importing Ray: fails fast
        try:
            import ray
        except ImportError:
            raise ValueError(RAY_MISSING) from None
        self.ray = ray
        self.started = False
        if not ray.is_initialized():
            # Workers share JAX's persistent compilation cache when one is set.
            env = {k: os.environ[k] for k in ("JAX_COMPILATION_CACHE_DIR", "FORMATION_CACHE_DIR") if k in os.environ}
            runtime_env = {"env_vars": env} if env else None
            if address:
                _init_with_timeout(ray, timeout_s, address=address, log_to_driver=False, logging_level="WARNING",
                                   runtime_env=runtime_env)
            else:
                ray.init(num_cpus=num_cpus or os.cpu_count(), include_dashboard=False,
                         log_to_driver=False, logging_level="WARNING", runtime_env=runtime_env)
            self.started = True
        self.cpus_per_task = cpus_per_task
        self.task = ray.remote(num_cpus=cpus_per_task, max_retries=2)(_ray_chunk)

    @property
    def workers(self) -> int:
        cpus = self.ray.cluster_resources().get("CPU", 1)
        return max(1, int(cpus // self.cpus_per_task))

    def run(self, spec: SweepSpec, chunks: Iterable[tuple[int, int]]) -> Iterator[ChunkResult]:
        """Submit the chunks and yield them as they finish."""
        ray = self.ray
        pending = list(chunks)[::-1]
        in_flight: dict = {}
        spec_ref = ray.put(spec)
        window = 2 * self.workers
        try:
            while pending or in_flight:
                while pending and len(in_flight) < window:
                    start, stop = pending.pop()
                    in_flight[self.task.remote(spec_ref, start, stop)] = (start, stop)
                ready, _ = ray.wait(list(in_flight), num_returns=1)
                for ref in ready:
                    start, stop = in_flight.pop(ref)
                    version, columns = ray.get(ref)
                    if version != formation.__version__:
                        raise ValueError(
                            f"Ray worker runs formation {version}, this driver {formation.__version__}; "
                            "install the same version on every node"
                        )
                    yield start, stop, columns
        finally:
            for ref in in_flight:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        """Shut down the Ray this backend started (a cluster it joined stays up)."""
        if self.started:
            self.ray.shutdown()
            self.started = False


def check_backend(name: str, address: str | None = None, connect_timeout_s: float | None = None) -> None:
    """Raise ``ValueError`` for a backend that cannot run (before any file is made)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r} (expected one of: {', '.join(BACKENDS)})")
    if name == "local" and address:
        raise ValueError("--address needs --backend ray")
    if name == "ray" and address:  # an address with nothing behind it fails here, before any file is made
        probe(address, connect_timeout_s)
    if name == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ValueError(RAY_MISSING) from None


def make_backend(name: str, address: str | None = None, num_cpus: int | None = None,
                 connect_timeout_s: float | None = None, threads: int | None = None) -> tuple[Callable, Callable]:
    """``(run, close)`` for a backend name; ``run(spec, chunks)`` yields finished chunks.

    ``threads``: chunks the local backend flies at once (:func:`local_threads`);
    a Ray worker flies one chunk at a time."""
    if name == "local":
        if address:
            raise ValueError("--address needs --backend ray")
        return (lambda spec, chunks: run_local(spec, chunks, threads)), lambda: None
    if name == "ray":
        backend = RayBackend(address=address, num_cpus=num_cpus, connect_timeout_s=connect_timeout_s)
        return backend.run, backend.close
    raise ValueError(f"unknown backend {name!r} (expected one of: {', '.join(BACKENDS)})")
