"""How ``--dist loadfile`` (``pyproject.toml``) hands the test files to the
xdist workers (``pytest_xdist_make_scheduler`` in ``tests/conftest.py``).

Compiles are the suite's cost, and a compiled program is shared only inside one
process (in memory) or through the persistent cache (on disk, once written).
xdist's plain ``loadfile`` sends each file to whichever worker is free, largest
file first, so two files that build the same programs ran side by side on the
two workers and compiled every program twice, at the same moment (measured:
``tests/env/test_parallel_api.py`` and ``test_spaces_state.py`` compiled the
adapter's ``reset`` and ``step`` of every bundled scenario each, in lock-step;
``docs/performance.md``, "The test suite").

So here:

* the files of one :data:`SHARED_PROGRAMS` family form one work unit: one
  worker runs them one after the other, and each program is compiled (or loaded
  from the cache) once;
* the units in :data:`LONG_FIRST` start first, in that order (each is one long
  serial item, a child pytest, that cannot be split, or a family too long to be
  left for the end); then the rest, the unit with more tests first, as xdist's
  own ordering.

Nothing here changes what runs: every collected test runs once, in the process
it ran in before (the isolated tiers and the float32 tier keep their children).
"""

from __future__ import annotations

from pathlib import Path

from xdist.scheduler import LoadFileScheduling

TESTS = Path(__file__).resolve().parent

#: Families of test files (paths under ``tests/``) that compile the same programs.
SHARED_PROGRAMS = {
    # The PettingZoo adapter's kernels of every bundled scenario (env_case.adapter
    # and fresh(): formation.env.parallel.kernels caches them per process), the
    # functional env of goto_v1 (fixture small_env) and the goto_pd_flight fixture
    # (tests/flights.py: a recorded float64 rollout and a scanned env flight).
    "env-kernels": (
        "env/test_parallel_api.py",
        "env/test_spaces_state.py",
        "env/test_render.py",
        "env/test_determinism.py",
        "env/test_promises.py",
        "env/test_functional.py",
        "test_pipeline.py",
    ),
    # The allocator's shared programs (tests/allocation/allocation_shared.py):
    # test_numerics pads its batches to test_solver's fixture shape.
    "allocation": ("allocation/test_numerics.py", "allocation/test_solver.py"),
}

#: Units started before the others, in this order: a unit is a family name or a file.
LONG_FIRST = ("env-kernels", "test_float32_tier.py", "test_isolated_tiers.py", "allocation")

# A renamed or removed file would silently leave its family: say so instead.
_missing = [p for paths in SHARED_PROGRAMS.values() for p in paths] + [u for u in LONG_FIRST if u not in SHARED_PROGRAMS]
_missing = [p for p in _missing if not (TESTS / p).is_file()]
if _missing:
    raise FileNotFoundError(f"tests/work_units.py names test files that do not exist: {_missing}")

_FAMILY_OF = {f"tests/{path}": name for name, paths in SHARED_PROGRAMS.items() for path in paths}
_RANK = {name if name in SHARED_PROGRAMS else f"tests/{name}": i for i, name in enumerate(LONG_FIRST)}


class SharedProgramScheduling(LoadFileScheduling):
    """``loadfile`` with the :data:`SHARED_PROGRAMS` families kept together and
    the :data:`LONG_FIRST` units started first."""

    def _split_scope(self, nodeid: str) -> str:
        path = nodeid.split("::", 1)[0]
        return _FAMILY_OF.get(path, path)

    def _assign_work_unit(self, node) -> None:
        # The workqueue is xdist's OrderedDict of units, the largest first; put
        # the earliest-ranked long unit at its head before xdist pops the head.
        waiting = [scope for scope in self.workqueue if scope in _RANK]
        if waiting:
            self.workqueue.move_to_end(min(waiting, key=_RANK.__getitem__), last=False)
        super()._assign_work_unit(node)
