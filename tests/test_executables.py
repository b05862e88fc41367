"""The executable store (:mod:`formation.executables`): what its key holds, that
a damaged entry is ignored, and (slow, fresh processes) that a warm store gives
the adapter's trajectory and the sweep's columns bit for bit without tracing
the step or the chunk program.

The quick tests compile nothing: keys are computed from host values and the
entry checks read files only."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation import executables as ex
from formation.executables import key as ex_key
from formation.executables import store as ex_store
from formation.env import FormationEnv, make_config

ROOT = Path(__file__).resolve().parents[1]


def _key(core, args=(np.zeros(2, np.uint32),), name="env-step"):
    return ex.program_key(name, core, args, compiler_options={"xla_cpu_use_fusion_emitters": False}, donate_argnums=(1,))


def test_key_follows_every_static_value():
    core = FormationEnv("goto_v1", make_config(action_mode="duty"))
    again = FormationEnv("goto_v1", make_config(action_mode="duty"))
    assert _key(core) == _key(again)
    for steps in (200, 201):
        longer = dataclasses.replace(core, config=dataclasses.replace(core.config, max_steps=steps))
        assert _key(longer) != _key(core)
    assert _key(dataclasses.replace(core, config=dataclasses.replace(core.config, max_steps=200))) != _key(longer)
    assert _key(FormationEnv("docking_v1", make_config(action_mode="duty"))) != _key(core)
    assert _key(core, name="env-reset") != _key(core)
    # The arguments' avals, weak types included.
    assert _key(core, args=(np.zeros(2, np.int32),)) != _key(core)
    assert _key(core, args=(np.zeros(3, np.uint32),)) != _key(core)
    assert ex.program_key("p", 1, (np.float32(1.0),)) != ex.program_key("p", 1, (1.0,))


def test_static_digest_hashes_values_not_shapes():
    a = {"w": np.array([1.0, 2.0], np.float32)}
    b = {"w": np.array([1.0, 2.5], np.float32)}
    assert ex.static_digest(a) != ex.static_digest(b)
    assert ex.static_digest(a) == ex.static_digest({"w": np.array([1.0, 2.0], np.float32)})
    assert ex.static_digest((0.1,)) != ex.static_digest((float(np.nextafter(0.1, 1.0)),))  # one ulp
    assert ex.static_digest((1,)) != ex.static_digest((1.0,))  # the type is part of the value
    with pytest.raises(ex.Unkeyable):
        ex.static_digest(object())
    ex_key._warned.discard("unkeyable")
    with pytest.warns(UserWarning, match="cannot key"):
        assert ex.program_key("p", object(), ()) is None  # an unknown static type: no key, no store


def test_key_follows_the_source(monkeypatch, tmp_path):
    (tmp_path / "m.py").write_text("x = 1\n")
    before = ex.tree_digest(tmp_path)
    (tmp_path / "m.py").write_text("x = 2\n")
    assert ex.tree_digest(tmp_path) != before
    core = FormationEnv("goto_v1", make_config(action_mode="duty"))
    key = _key(core)
    monkeypatch.setattr(ex_key, "source_digest", lambda: "another source")
    ex_key._process_digest.cache_clear()
    try:
        assert _key(core) != key
    finally:
        ex_key._process_digest.cache_clear()


def test_store_follows_the_switches(monkeypatch, tmp_path):
    monkeypatch.setenv(ex.ENV_VAR, "off")
    assert ex.store_dir() is None
    monkeypatch.setenv(ex.ENV_VAR, str(tmp_path / "s"))
    assert ex.store_dir() == tmp_path / "s"
    monkeypatch.setenv("FORMATION_CACHE_DIR", "off")
    assert ex.store_dir() is None


def test_damaged_entry_is_ignored(tmp_path):
    ex_key._warned.discard("corrupt")
    path = ex_store._entry_path(tmp_path, "p", "k")
    ex_store._write(path, b"payload")
    assert ex_store._read(path) == b"payload"
    path.write_bytes(path.read_bytes()[:-2])  # truncated
    with pytest.warns(UserWarning, match="damaged"):
        assert ex_store._read(path) is None
    assert ex.load(tmp_path, "p", "k") is None  # warned once per process: no second warning
    path.write_bytes(b"not an entry")
    assert ex.load(tmp_path, "p", "k") is None
    assert ex.load(tmp_path, "p", "missing") is None
    assert not list(tmp_path.glob(".*.tmp"))


#: A child: the adapter over two scenarios, episodes with resets, 40+ steps,
#: every output and ``state()`` hashed; traces of the step's body counted.
CHILD = r"""
import hashlib, json, sys
import numpy as np
import formation
from formation.env import FormationEnv
traces = []
real = FormationEnv.step_command
def counted(self, *a, **k):
    traces.append(1)
    return real(self, *a, **k)
FormationEnv.step_command = counted
out = {}
for name, mode in (("goto_v1", "wrench"), ("rendezvous_v1", "motion")):
    env = formation.parallel_env(scenario=name, action_mode=mode)
    rng = np.random.default_rng(0)
    h = hashlib.sha256()
    for ep in range(3):
        obs, _ = env.reset(seed=ep)
        h.update(np.asarray([obs[a] for a in env.possible_agents]).tobytes())
        for _ in range(15):
            acts = {a: rng.uniform(-1, 1, 3).astype(np.float32) if mode == "wrench" else int(rng.integers(0, env.action_space(a).n)) for a in env.agents}
            o, r, te, tr, info = env.step(acts)
            for a in o:
                h.update(o[a].tobytes()); h.update(np.float64(r[a]).tobytes()); h.update(repr((te[a], tr[a], sorted(info[a].items()))).encode())
            h.update(env.state().tobytes())
            if not env.agents:
                break
    out[name] = [h.hexdigest(), env._step_fn.loaded is not None and env._reset_fn.loaded is not None]
out["step_traces"] = len(traces)
print(json.dumps(out))
"""


def _child(store: str) -> dict:
    env = dict(os.environ, FORMATION_EXECUTABLE_STORE=store)
    done = subprocess.run([sys.executable, "-c", CHILD], env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


@pytest.mark.slow
def test_warm_store_gives_the_same_trajectory_without_tracing(tmp_path):
    """Store cold, warm, damaged and off: the same trajectories bit for bit;
    a warm store traces no step (the suite's persistent cache is shared)."""
    store = tmp_path / "store"
    cold, _ = _child(str(store))
    assert not cold["goto_v1"][1] and cold["step_traces"] == 2
    entries = list(store.glob("env-*.bin"))
    assert len(entries) == 4  # reset and step of each scenario
    # No executable inside (those are megabytes): each names JAX's own entry.
    assert all(e.stat().st_size < 64_000 for e in entries)
    warm, _ = _child(str(store))
    assert warm["goto_v1"][1] and warm["rendezvous_v1"][1] and warm["step_traces"] == 0
    for entry in store.glob("env-step-*.bin"):
        entry.write_bytes(entry.read_bytes()[:100])  # truncated
    damaged, err = _child(str(store))
    assert "damaged" in err and damaged["step_traces"] == 2
    rewritten, _ = _child(str(store))
    assert rewritten["step_traces"] == 0
    off, _ = _child("off")
    assert off["step_traces"] == 2 and not off["goto_v1"][1]
    for run in (warm, damaged, rewritten, off):
        assert run["goto_v1"][0] == cold["goto_v1"][0] and run["rendezvous_v1"][0] == cold["rendezvous_v1"][0]


def _chunk_key(spec):
    """The sweep's chunk program and its store key (no trace, no compile)."""
    from formation.rollout import compiled
    from formation.sweep.runner import prepare
    from formation.sweep.spec import run_keys

    program = compiled(prepare(spec), dtype=np.float32)
    keys = run_keys(spec.seed, np.zeros(spec.batch_size, np.int64))
    return program, ex.program_key(program.name, program.static, (keys,))


def test_chunk_program_key_follows_the_sweep():
    """The chunk program is keyed by its scenario (varied fields, policy) and
    batch shape; the seed and the run count at one batch size are not in it."""
    from formation.sweep import make_spec

    base = dict(runs=40, seed=1, vary=("agents.s1.mass_kg=normal(4.436,0.05)",), policy="pose_pd", chunk_size=20)
    program, key = _chunk_key(make_spec("goto_v1", **base))
    assert isinstance(program, ex.Program) and program.name == "rollout-batch" and key is not None
    assert _chunk_key(make_spec("goto_v1", **base))[1] == key
    assert _chunk_key(make_spec("goto_v1", **dict(base, seed=2)))[1] == key  # the keys are arguments
    assert _chunk_key(make_spec("goto_v1", **dict(base, runs=60)))[1] == key  # same batch of 20
    others = [
        dict(base, chunk_size=10),  # the batch's shape
        dict(base, vary=("agents.s1.mass_kg=normal(4.436,0.06)",)),  # a varied value
        dict(base, vary=()),
        dict(base, policy="pose_lqr"),  # the controllers
    ]
    keys = {_chunk_key(make_spec("goto_v1", **o))[1] for o in others}
    keys.add(_chunk_key(make_spec("docking_v1", **dict(base, vary=())))[1])
    assert key not in keys and len(keys) == len(others) + 1


#: A child: the sweep's chunk program compiled or loaded, chunks flown from
#: two threads on it, every column hashed (numbers by their bytes, so NaN-aware).
SWEEP_CHILD = r"""
import hashlib, json
import numpy as np
from formation.sweep import make_spec
from formation.sweep.backends import run_local
from formation.sweep.runner import get_runner
spec = make_spec("goto_v1", runs=48, seed=3, vary=("agents.s1.pressure_bar=uniform(5.5,30)",), policy="pose_pd", chunk_size=16)
runner = get_runner(spec)
stages = runner.compile()
h = hashlib.sha256()
for start, stop, cols in sorted(run_local(spec, [(0, 16), (16, 32), (32, 48)], threads=2), key=lambda c: c[0]):
    for name in sorted(cols):
        col = np.asarray(cols[name])
        h.update(name.encode()); h.update(repr(col.tolist()).encode() if col.dtype == object else np.ascontiguousarray(col).tobytes())
from formation.rollout import compiled
print(json.dumps({"hash": h.hexdigest(), "stages": sorted(stages), "loaded": compiled(runner.scenario, dtype=np.float32).loaded is not None}))
"""


@pytest.mark.slow
def test_warm_store_gives_the_same_sweep_without_tracing(tmp_path):
    """The chunk program, store cold, warm and off: the same columns bit for
    bit, chunks flown from two threads; a warm store loads without tracing."""
    store = tmp_path / "store"

    def child(value):
        env = dict(os.environ, FORMATION_EXECUTABLE_STORE=value)
        done = subprocess.run([sys.executable, "-c", SWEEP_CHILD], env=env, cwd=ROOT, capture_output=True, text=True, check=True)
        return json.loads(done.stdout.strip().splitlines()[-1])

    cold = child(str(store))
    assert cold["stages"] == ["compile", "lower", "trace"] and not cold["loaded"]
    (entry,) = store.glob("rollout-batch-*.bin")
    assert entry.stat().st_size < 64_000  # an index entry, not an executable
    warm = child(str(store))
    assert warm["stages"] == ["load"] and warm["loaded"]
    off = child("off")
    assert off["stages"] == ["compile", "lower", "trace"] and not off["loaded"]
    assert warm["hash"] == cold["hash"] == off["hash"]


#: A child on a private, empty cache: the adapter's first step, then (unless
#: it is told to leave at once with ``os._exit``) 10 more, every output hashed.
DEFER_CHILD = r"""
import hashlib, json, os, sys
import numpy as np
import formation
env = formation.parallel_env(scenario="goto_v1", action_mode="wrench")
obs, _ = env.reset(seed=1)
h = hashlib.sha256(np.asarray([obs[a] for a in env.possible_agents]).tobytes())
rng = np.random.default_rng(0)
for i in range(11):
    o, r, te, tr, info = env.step({a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents})
    if sys.argv[1] == "exit-now":
        os._exit(0)
    for a in o:
        h.update(o[a].tobytes()); h.update(np.float64(r[a]).tobytes())
print(json.dumps({"hash": h.hexdigest(), "loaded": env._step_fn.loaded is not None}))
"""


@pytest.mark.slow
def test_deferred_cache_write_leaves_whole_entries(tmp_path):
    """The step's persistent-cache entry is written from its second call on: a
    cold start that exits normally leaves JAX's entry and the store's, and the
    next start loads both; one that leaves at once (``os._exit``) leaves no
    partial entry, and every store entry names an entry that is there."""
    from jax._src import compilation_cache

    def child(cache, how="normal"):
        env = dict(os.environ, FORMATION_CACHE_DIR=str(cache))
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        env.pop("FORMATION_EXECUTABLE_STORE", None)
        done = subprocess.run([sys.executable, "-c", DEFER_CHILD, how], env=env, cwd=ROOT, capture_output=True, text=True, check=True)
        lines = done.stdout.strip().splitlines()
        return json.loads(lines[-1]) if lines else None

    def whole(cache):
        entries = sorted(cache.glob("*-cache"))
        for entry in entries:  # each one decompresses: none is partial
            assert compilation_cache.decompress_executable(entry.read_bytes())
        index = list((cache / "executables").glob("env-*.bin"))
        for item in index:  # the index names only entries that are written
            assert any(e.name[: -len("-cache")] in item.read_bytes().decode("latin-1") for e in entries)
        # (small helpers may be written too where they take over the cache's minimum compile time)
        return sum(e.name.startswith(("jit_reset-", "jit_step-")) for e in entries), len(index)

    cache = tmp_path / "cache"
    cold = child(cache)
    assert not cold["loaded"] and whole(cache) == (2, 2)
    warm = child(cache)
    assert warm["loaded"] and warm["hash"] == cold["hash"]
    left = tmp_path / "left"
    assert child(left, "exit-now") is None
    whole(left)
    again = child(left)
    assert again["hash"] == cold["hash"] and whole(left) == (2, 2)
