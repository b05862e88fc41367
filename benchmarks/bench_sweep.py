"""Monte Carlo throughput: a batched sweep against one run at a time.

Measures, on the bundled ``docking_v1`` scenario (2 sliders, 90 s = 180
control steps of 50 substeps):

1. ``formation.sweep.run_sweep`` on the local backend: ``--runs`` (10,000)
   dispersed runs in chunks, Parquet parts and the final file included. The
   compile is timed apart (one warm-up chunk), and the sweep is then timed
   warm; "cold" is their sum, what ``formation sweep`` takes from a fresh process.
   The compile is also split into its stages: tracing the batched rollout,
   lowering it, and XLA's compile (or, with a warm persistent cache, loading
   the executable).
2. The same runs one at a time through the unbatched rollout
   (``formation.rollout.run_batch`` with one key: jitted, batch of 1) on a
   subset, scaled to ``--runs``. These are exactly the sweep's runs.
3. Episodes one at a time through the PettingZoo ``ParallelEnv``
   (``formation.env.parallel_env("docking_v1")``), on a subset, scaled. The env
   does not run the scenario's controllers (a learner supplies actions), so the
   episodes are stepped with zero wrenches for the scenario's 180 steps: this
   times the env's per-step dict loop over the same world, not the same flights.

Prints Markdown tables; never asserts. Usage:
``python benchmarks/bench_sweep.py [--quick] [--runs N] [--chunk-size K]``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from common import machine, print_table  # noqa: E402
from formation.sweep import make_spec, run_sweep  # noqa: E402
from formation.sweep.runner import get_runner  # noqa: E402

SCENARIO = "docking_v1"


def _clock():
    return time.perf_counter(), time.process_time()


def _since(t):
    w, c = _clock()
    return w - t[0], c - t[1]


def bench_batched(runs: int, chunk_size: int, out_dir: Path) -> dict:
    spec = make_spec(SCENARIO, runs=runs, seed=0, chunk_size=chunk_size)
    t = _clock()
    runner = get_runner(spec)
    stages = runner.compile()  # trace, lower, compile (or load from the persistent cache)
    runner(0, min(spec.batch_size, runs))  # the first chunk reuses it
    compile_wall, compile_cpu = _since(t)
    t1 = _clock()
    runner(0, min(spec.batch_size, runs))
    chunk_wall = _since(t1)[0]
    t = _clock()
    result = run_sweep(spec, out_dir / "bench.parquet", progress=False)
    wall, cpu = _since(t)
    return dict(spec=spec, compile_wall=compile_wall - chunk_wall, compile_cpu=compile_cpu, wall=wall, cpu=cpu,
                chunk_wall=chunk_wall, success=float(np.mean(result.columns["success"])), stages=stages)


def bench_one_at_a_time(spec, subset: int) -> dict:
    from formation.rollout import run_batch
    from formation.sweep.runner import prepare
    from formation.sweep.spec import run_keys

    scenario = prepare(spec)
    keys = run_keys(spec.seed, np.arange(subset + 1))
    t = _clock()
    run_batch(scenario, keys[:1])  # compile
    compile_wall = _since(t)[0]
    t = _clock()
    ok = [bool(run_batch(scenario, keys[i : i + 1])["success"][0]) for i in range(1, subset + 1)]
    wall, cpu = _since(t)
    return dict(compile_wall=compile_wall, wall=wall, cpu=cpu, n=subset, success=float(np.mean(ok)))


def bench_pettingzoo(subset: int) -> dict | None:
    try:
        from formation.env import parallel_env
    except ImportError as exc:  # pragma: no cover
        print(f"(PettingZoo env not importable: {exc})")
        return None
    env = parallel_env(SCENARIO)
    steps = env.scenario.n_steps
    zero = {a: np.zeros(3, np.float32) for a in env.possible_agents}
    t = _clock()
    env.reset(seed=0)
    env.step(zero)  # compile
    compile_wall = _since(t)[0]
    t = _clock()
    n_steps = 0
    for ep in range(subset):
        env.reset(seed=ep + 1)
        for _ in range(steps):
            if not env.agents:
                break
            env.step({a: zero[a] for a in env.agents})
            n_steps += 1
    wall, cpu = _since(t)
    return dict(compile_wall=compile_wall, wall=wall, cpu=cpu, n=subset, steps=n_steps)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1,000 runs and small subsets (about a minute)")
    ap.add_argument("--runs", type=int, default=None, help="runs of the batched sweep (default 10,000; quick 1,000)")
    ap.add_argument("--chunk-size", type=int, default=1024)
    ap.add_argument("--subset", type=int, default=None, help="runs flown one at a time (default 20; quick 4)")
    args = ap.parse_args(argv)
    runs = args.runs or (1000 if args.quick else 10_000)
    subset = args.subset or (4 if args.quick else 20)
    print(f"machine: {machine()}")
    print(f"load average before: {os.getloadavg()[0]:.2f} (other processes share these cores)")
    print(f"scenario {SCENARIO}; jax x64={jax.config.jax_enable_x64}\n")
    with tempfile.TemporaryDirectory() as tmp:
        b = bench_batched(runs, args.chunk_size, Path(tmp))
    spec = b["spec"]
    one = bench_one_at_a_time(spec, subset)
    pz = bench_pettingzoo(subset)
    per_run = b["wall"] / runs  # warm sweep, s per run
    cold = b["wall"] + b["compile_wall"]

    def row(name, n, batch, wall, cpu):
        return [name, n, batch, wall, cpu, n / wall, wall / n * 10_000, (wall / n) / per_run]

    rows = [
        row("sweep, local backend (warm)", runs, spec.batch_size, b["wall"], b["cpu"]),
        row("sweep, local backend (cold: + compile)", runs, spec.batch_size, cold, b["cpu"] + b["compile_cpu"]),
        row("unbatched rollout, one run at a time", one["n"], 1, one["wall"], one["cpu"]),
    ]
    if pz:
        rows.append(row("PettingZoo ParallelEnv, one episode at a time", pz["n"], 1, pz["wall"], pz["cpu"]))
    rows[1][6] = b["wall"] / runs * 10_000 + b["compile_wall"]  # compile once, not per run
    print_table(["method", "runs timed", "batch", "wall s", "cpu s", "runs/s", "est. s for 10,000", "s/run vs warm sweep"], rows)
    print()
    print(f"compile: batched chunk {b['compile_wall']:.1f} s, unbatched {one['compile_wall']:.1f} s"
          + (f", PettingZoo step {pz['compile_wall']:.1f} s" if pz else ""))
    print("batched chunk's compile by stage (wall / CPU s; 'compile' loads the executable when the cache is warm): "
          + ", ".join(f"{k} {w:.2f} / {c:.2f}" for k, (w, c) in b["stages"].items()))
    print(f"one warm chunk of {spec.batch_size} runs: {b['chunk_wall']:.2f} s; success rate {100 * b['success']:.2f} %"
          f" (unbatched subset {100 * one['success']:.0f} %)")
    if pz:
        print(f"PettingZoo: {pz['steps']} env steps, {pz['steps'] / pz['wall']:.0f} steps/s (zero actions; not the scenario's controllers)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
