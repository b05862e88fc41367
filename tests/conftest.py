"""Shared test setup, and the two precision tiers that ``python -m pytest`` runs.

* The main tier (every test outside ``tests/float32/``) runs with JAX's x64
  flag on, so float64 is available: tests pick dtypes explicitly, and the
  package's default stays float32.
* The float32 tier (``tests/float32/``) runs with x64 **off**, as users run the
  package (float32 arrays, int32 indices, weak types as in production). JAX
  fixes the flag before anything is traced, so one process cannot hold both:
  ``tests/test_float32_tier.py`` runs the tier in a child pytest with
  ``FORMATION_TEST_X64=0``. Run it alone with
  ``FORMATION_TEST_X64=0 python -m pytest tests/float32``.

The child compiles its own few functions (the tier is kept small for that);
``JAX_COMPILATION_CACHE_DIR``, if set, is shared with it.
"""

import os
from pathlib import Path

import jax
import pytest

#: Whether this process runs the main tier (x64 on) or the float32 tier.
X64 = os.environ.get("FORMATION_TEST_X64", "1") != "0"
jax.config.update("jax_enable_x64", X64)

# One persistent compilation cache for the whole test run, the float32 child
# and the CLI subprocesses included (they inherit the variable), apart from the
# user's own cache: a second run of the suite loads its compiles from disk.
os.environ.setdefault("FORMATION_CACHE_DIR", str(Path.home() / ".cache" / "formation" / "jax-tests"))
from formation.cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()
# Every compile goes to the test cache, however short: the package stores only
# compiles of 0.2 s or more (formation.cache.MIN_COMPILE_TIME_S), but a warm
# suite then compiled about 3,400 small programs again on every run (eager ops,
# small jitted helpers; a jax.monitoring count), where loading each costs less.
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)

from flights import fly  # noqa: E402  (after the x64 flag: it imports the package)

FLOAT32_TIER = Path(__file__).resolve().parent / "float32"

#: The isolated tiers: tests that load torch or start Ray in the test process run
#: in a child pytest of their own (``tests/test_isolated_tiers.py``), never in the
#: workers that compile the rest. With torch (imported at collection by these
#: files) and Ray loaded beside XLA, two runs of the integrated suite each lost
#: workers to a C++ abort inside JAX's executable serialization (the persistent
#: compile cache's write); not reproduced alone (docs/performance.md).
from tiers import ISOLATED, MARKED_TIERS, TORCH_FILES  # noqa: E402

collect_ignore = [] if ISOLATED == "torch" else list(TORCH_FILES)

#: The xdist workers get the files that compile the same programs together, and
#: the long serial units first (``tests/work_units.py``).
from work_units import SharedProgramScheduling


@pytest.hookimpl(optionalhook=True)  # so that `-p no:xdist` still runs
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadfile`` (``pyproject.toml``) with the shared-program families kept in one worker."""
    if config.getvalue("dist") == "loadfile":
        return SharedProgramScheduling(config, log)
    return None


def pytest_collection_modifyitems(config, items):
    """Keep each tier in its own process."""
    for item in items:
        tier = next((m for m in MARKED_TIERS if item.get_closest_marker(m) is not None), None)
        if tier is not None and ISOLATED != tier:
            item.add_marker(pytest.mark.skip(reason=f"{tier} tier: runs in its own process (tests/test_isolated_tiers.py)"))
            continue
        in_tier = FLOAT32_TIER in Path(str(item.fspath)).resolve().parents
        if X64 and in_tier:
            item.add_marker(pytest.mark.skip(reason="float32 tier: runs with x64 off in its own process (tests/test_float32_tier.py)"))
        elif not X64 and not in_tier:
            item.add_marker(pytest.mark.skip(reason="main tier: needs x64 on (run without FORMATION_TEST_X64=0)"))


@pytest.fixture(scope="session")
def goto_pd_flight():
    """``goto_v1`` under ``pose_pd``, noise-free, by the rollout and the env (``tests/flights.py``)."""
    return fly()
