"""The executable store's key (:mod:`formation.executables.key`): what does not
change a compiled program does not change the key, and what does, does.

The quick test compiles nothing: a fresh process (so that JAX's global options
and the environment can change without touching this worker) computes keys of
one static configuration and prints them. The slow test lowers the sweep's
chunk program of one scenario loaded by two paths and compares the programs."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from formation.executables import key as ex_key

ROOT = Path(__file__).resolve().parents[1]

# Each case sets the environment or JAX's options, then prints its key of the
# same program (goto_v1's scenario as the static value, one uint32 argument).
_PROBE = r"""
import dataclasses, json, os, sys
import numpy as np
import jax
from formation.executables import key as ex_key
from formation.scenario import load
from formation.inputs import SCENARIO_DIR

path = (SCENARIO_DIR / "goto_v1.toml").resolve()
scenario = load(path)
args = (np.zeros(2, np.uint32),)
out = {}

def key(static=scenario, name="rollout-batch"):
    ex_key._process_digest.cache_clear()
    return ex_key.program_key(name, static, args)

out["base"] = key()
# What leaves the program as it is.
out["relative source"] = key(load(os.path.relpath(path)))
out["other source"] = key(dataclasses.replace(scenario, source="somewhere/else.toml"))
os.environ.update(JAX_COMPILATION_CACHE_DIR="/elsewhere", JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.2",
                  JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES="none", JAX_ENABLE_X64="0")
out["cache variables (the CLI's)"] = key()
for name, value in (("jax_persistent_cache_min_compile_time_secs", 7.0), ("jax_persistent_cache_min_entry_size_bytes", 123)):
    before = getattr(jax.config, name)
    jax.config.update(name, value)
    out[name] = key()
    jax.config.update(name, before)
for name in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES", "JAX_ENABLE_X64"):
    del os.environ[name]
# What changes it (each undone before the next).
out["description"] = key(dataclasses.replace(scenario, description=scenario.description + "."))
out["duration"] = key(dataclasses.replace(scenario, duration_s=scenario.duration_s + 0.5))
out["name"] = key(name="env-step")
jax.config.update("jax_enable_x64", not jax.config.jax_enable_x64)
out["x64"] = key()
jax.config.update("jax_enable_x64", not jax.config.jax_enable_x64)
with jax.default_matmul_precision("highest"):
    out["matmul precision"] = key()
jax.config.update("jax_default_prng_impl", "rbg")
out["prng"] = key()
jax.config.update("jax_default_prng_impl", "threefry2x32")
os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_cpu_enable_fast_math=true"
out["XLA_FLAGS"] = key()
os.environ["JAX_SOMETHING_UNKNOWN"] = "1"  # no config option's: kept, as it might change a program
out["unknown JAX_ variable"] = key()
print(json.dumps(out))
"""

SAME = ("relative source", "other source", "cache variables (the CLI's)", "jax_persistent_cache_min_compile_time_secs", "jax_persistent_cache_min_entry_size_bytes")
DIFFERENT = ("description", "duration", "name", "x64", "matmul precision", "prng", "XLA_FLAGS", "unknown JAX_ variable")


def test_key_ignores_what_leaves_the_program_and_follows_what_changes_it():
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") and k != "XLA_FLAGS"}
    proc = subprocess.run([sys.executable, "-c", _PROBE], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    keys = json.loads(proc.stdout.strip().splitlines()[-1])
    base = keys["base"]
    assert base is not None
    for case in SAME:
        assert keys[case] == base, case
    for case in DIFFERENT:
        assert keys[case] not in (None, base), case
    assert len({keys[c] for c in DIFFERENT}) == len(DIFFERENT)  # and from each other


def test_left_out_names_exist():
    """A renamed field or option would silently come back into the key (a miss,
    never a wrong executable): fail here instead."""
    from jax._src import config as jax_config

    from formation.scenario.schema import Scenario

    assert ex_key.CACHE_PLACEMENT_OPTIONS <= set(jax_config.config._value_holders)
    assert ex_key.CLIENT_OPTIONS <= set(jax_config.config._value_holders)
    assert set(ex_key.MESSAGE_ONLY_FIELDS) == {f"{Scenario.__module__}.{Scenario.__qualname__}"}
    assert ex_key.MESSAGE_ONLY_FIELDS[f"{Scenario.__module__}.{Scenario.__qualname__}"] <= {f.name for f in dataclasses.fields(Scenario)}


@pytest.mark.slow
def test_scenario_source_does_not_change_the_program(tmp_path):
    """The sweep's chunk program of goto_v1 loaded by its bundled name and from
    a copy elsewhere: the same lowered program (so one key is right for both)."""
    from formation import rollout
    from formation.inputs import SCENARIO_DIR
    from formation.scenario import load

    copy = tmp_path / "goto_v1.toml"
    copy.write_bytes((SCENARIO_DIR / "goto_v1.toml").read_bytes())
    a, b = load("goto_v1"), load(copy)
    assert a.source != b.source and a == dataclasses.replace(b, source=a.source)
    keys = rollout.run_keys(0, 0, 2)
    texts = [rollout.compiled(s).lower(keys).as_text() for s in (a, b)]
    assert texts[0] == texts[1]
    assert rollout.compiled(a).key((keys,)) == rollout.compiled(b).key((keys,))
