"""Throughput of the batched JAX allocator against a qpsolvers + piqp loop.

Prints one table: solves per second against batch size, float32 and float64,
beside piqp solving the same problems one at a time (timed on a subset), and the
ratio. Compile time (first call) is reported apart and excluded from the rates;
every timing ends with ``block_until_ready``; a rate is the best of several runs.

    python benchmarks/bench_allocation.py            # full table, up to 1,000,000
    python benchmarks/bench_allocation.py --quick    # small batches, fewer repeats
    python benchmarks/bench_allocation.py --host-devices 2   # shard over 2 CPU devices
    python benchmarks/bench_allocation.py --warm     # warm start vs cold (docs/allocation.md)
    python benchmarks/bench_allocation.py --compile  # compile time, HLO size, run time

Two piqp rates are measured: ``piqp QP`` is one call of the paper's QP per problem
at piqp's default tolerances (the cheapest piqp loop; it cannot answer an
unreachable demand, so it is timed on the reachable half), and ``piqp ref`` is
:func:`formation.allocation.solve_reference` (the same lexicographic problem as the
JAX solver, tight tolerances, one to three QPs per problem). Ratios are against the
faster, ``piqp QP``.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time


def _parse():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="batches 256 and 4096, fewer repeats")
    p.add_argument("--host-devices", type=int, default=1, help="shard the batch over this many CPU devices")
    p.add_argument("--piqp-count", type=int, default=1000, help="problems in the piqp subset")
    p.add_argument("--warm", action="store_true", help="only the warm-start table (settle steps, accuracy)")
    p.add_argument("--compile", action="store_true", help="only the compile table: solve and the world's wrench step")
    return p.parse_args()


ARGS = _parse() if __name__ == "__main__" else None
if ARGS is not None and ARGS.host_devices > 1:
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={ARGS.host_devices}"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import qpsolvers  # noqa: E402

from formation.allocation import PAPER_FAST_F64, default_weights, solve, solve_reference  # noqa: E402
from formation.allocation.problems import random_problems  # noqa: E402
from formation.params import paper_thrusters  # noqa: E402
from formation.thrusters import nominal_wrench_matrix  # noqa: E402

SEED = 7


def _cpu_name() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def piqp_rates(a, w, probs, count):
    """(paper-QP rate, reference rate, paper-QP rate by CPU time) in solves per
    second, one problem at a time."""
    n = a.shape[1]
    reach = np.where(probs.reachable)[0][:count]
    t, c = time.perf_counter(), time.process_time()
    for i in reach:
        qpsolvers.solve_qp(np.eye(n), np.zeros(n), A=a, b=probs.b[i], lb=probs.lb[i], ub=probs.ub[i], solver="piqp")
    qp_rate = len(reach) / (time.perf_counter() - t)
    qp_cpu_rate = len(reach) / (time.process_time() - c)
    idx = np.arange(min(count, len(probs.b)))
    idx = np.concatenate([idx[: len(idx) // 2], len(probs.b) - 1 - idx[: len(idx) - len(idx) // 2]])  # both halves
    t = time.perf_counter()
    for i in idx:
        solve_reference(a, probs.b[i], probs.lb[i], probs.ub[i], weights=w)
    ref_rate = len(idx) / (time.perf_counter() - t)
    return qp_rate, ref_rate, qp_cpu_rate


def jax_rate(a, probs, batch, dtype, repeats, sharding, kwargs):
    """(compile seconds, solves per second by wall clock, by CPU time) for one batch size."""
    reps = -(-batch // len(probs.b))
    take = lambda v: np.tile(v, (reps,) + (1,) * (v.ndim - 1))[:batch]  # noqa: E731
    args = [jnp.asarray(take(v), dtype) for v in (probs.b, probs.lb, probs.ub)]
    if sharding is not None and batch % len(jax.devices()) == 0:
        args = [jax.device_put(v, sharding) for v in args]
    a = jnp.asarray(a, dtype)
    fn = jax.jit(lambda *x: solve(a, *x, **kwargs).thrust_n)
    t = time.perf_counter()
    fn(*args).block_until_ready()
    compile_s = time.perf_counter() - t
    best = best_cpu = float("inf")
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn(*args).block_until_ready()
        best = min(best, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.process_time() - c)
    return compile_s, batch / best, batch / best_cpu


def warm_table(a, trajectories=256, steps=100, seed=3) -> None:
    """Warm (``dual0`` = previous step's dual) against cold on controller-like
    demand trajectories: settle steps and thrust error against a 40-step float64 solve."""
    rng = np.random.default_rng(seed)
    t = 0.1 * np.arange(steps)
    shape = (trajectories, 3, 3)
    freq, phase = rng.uniform(0.05, 0.5, shape), rng.uniform(0, 2 * np.pi, shape)
    amp = rng.uniform(0, 1.2, shape) * np.array([1, 1, 0.15])[None, :, None]
    b = np.sum(amp[None] * np.sin(2 * np.pi * freq[None] * t[:, None, None, None] + phase[None]), axis=-1)
    lb = np.zeros((trajectories, a.shape[1]))
    ub = np.where(rng.random(lb.shape) < 0.1, 0.0, 0.7)
    ref = [np.asarray(solve(a, b[k], lb, ub, iterations=40, first=20, searched=40).thrust_n) for k in range(steps)]
    out = np.mean([np.asarray(solve(a, b[k], lb, ub).saturated) for k in range(steps)])
    print(f"{trajectories} trajectories x {steps} steps, {out:.0%} of demands out of reach")
    print(f"{'dtype':>8} | {'budget':>22} | {'start':>5} | {'settle mean':>11} | {'p99':>4} | {'max err N':>9} | {'p99.9 N':>8}")
    for dtype, short in ((jnp.float32, dict(iterations=6, first=2, searched=2)), (jnp.float64, dict(iterations=8, first=4, searched=4))):
        a_d, lb_d, ub_d = (jnp.asarray(v, dtype) for v in (a, lb, ub))
        for budget in ({}, short):
            cold_fn = jax.jit(lambda bb: solve(a_d, bb, lb_d, ub_d, track_iterations=True, **budget))
            warm_fn = jax.jit(lambda bb, d0: solve(a_d, bb, lb_d, ub_d, dual0=d0, track_iterations=True, **budget))
            stats = {"cold": ([], []), "warm": ([], [])}
            dual = None
            for k in range(steps):
                bb = jnp.asarray(b[k], dtype)
                cold = cold_fn(bb)
                warm = cold if dual is None else warm_fn(bb, dual)
                dual = warm.dual
                if k:
                    for key, r in (("cold", cold), ("warm", warm)):
                        stats[key][0].append(np.asarray(r.iterations))
                        stats[key][1].append(np.abs(np.asarray(r.thrust_n, np.float64) - ref[k]).max(-1))
            for key, (its, errs) in stats.items():
                its, errs = np.concatenate(its), np.concatenate(errs)
                name = "default" if not budget else "/".join(str(budget[k]) for k in ("iterations", "first", "searched"))
                print(f"{jnp.dtype(dtype).name:>8} | {name:>22} | {key:>5} | {its.mean():11.2f} | {np.quantile(its, 0.99):4.0f} | "
                      f"{errs.max():9.1e} | {np.quantile(errs, 0.999):8.1e}")
            sys.stdout.flush()


def compile_cost(fn, *args, repeats=5):
    """(trace+lower s, compile wall s, compile CPU s, lowered KB, optimized KB, run
    s per call (best), run CPU s per call (best)) of ``jax.jit(fn)(*args)``.
    Compile CPU is this process's CPU time (XLA:CPU compiles on its own threads)."""
    t, c = time.perf_counter(), time.process_time()
    lowered = jax.jit(fn).lower(*args)
    lower_s = time.perf_counter() - t
    t, c = time.perf_counter(), time.process_time()
    compiled = lowered.compile()
    compile_s, compile_cpu = time.perf_counter() - t, time.process_time() - c
    lowered_kb = len(lowered.as_text()) / 1e3
    optimized_kb = len(compiled.as_text()) / 1e3
    jax.block_until_ready(compiled(*args))
    best = best_cpu = float("inf")
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        jax.block_until_ready(compiled(*args))
        best, best_cpu = min(best, time.perf_counter() - t), min(best_cpu, time.process_time() - c)
    return lower_s, compile_s, compile_cpu, lowered_kb, optimized_kb, best, best_cpu


def compile_table(a, probs) -> None:
    """Compile cost of :func:`solve` (float32, batch 4096 and one problem) and of
    the world's control step with allocation (``formation.world.step_wrench``, one
    table of 4 sliders as ``ParallelEnv`` steps it, and 256 tables under ``vmap``)
    beside the same step with thrusts given (``step``: no allocator)."""
    from formation.world import default_world_params, initial_world_state, step, step_wrench

    print(f"{'program':>44} | {'lower s':>7} | {'compile s':>9} | {'compile cpu s':>13} | {'HLO KB':>7} | {'opt HLO KB':>10} | {'run ms':>8} | {'run cpu ms':>10}")
    print("-" * 134)
    cases = []
    a32 = jnp.asarray(a, jnp.float32)
    for batch in (4096, 1):
        b, lb, ub = (jnp.asarray(v[:batch], jnp.float32) for v in (probs.b, probs.lb, probs.ub))
        cases.append((f"solve float32 batch {batch}", lambda b, lb, ub: solve(a32, b, lb, ub).thrust_n, (b, lb, ub)))
    rng = np.random.default_rng(0)
    for n_envs in (1, 256):
        params = default_world_params(4)
        pos = np.stack(np.meshgrid([1.0, 2.0], [1.0, 2.0]), -1).reshape(4, 2)
        s = np.zeros((n_envs, 4, 6))
        s[..., :2] = pos
        s[..., 2] = rng.uniform(-np.pi, np.pi, (n_envs, 4))
        states = jax.vmap(lambda x: initial_world_state(params, x, 200.0))(jnp.asarray(s, jnp.float32))
        wrench = jnp.asarray(rng.uniform(-1, 1, (n_envs, 4, 3)) * np.array([0.8, 0.8, 0.1]), jnp.float32)
        duty = jnp.asarray(rng.uniform(0, 0.7, (n_envs, 4, 8)), jnp.float32)
        keys = jax.random.split(jax.random.key(0), n_envs)
        one = lambda tree: jax.tree_util.tree_map(lambda x: x[0], tree)  # noqa: E731
        for name, fn, cmd in (("step_wrench", step_wrench, wrench), ("step (thrusts given)", step, duty)):
            if n_envs == 1:
                call = lambda st, u, k, fn=fn: fn(params, st, u, key=k)  # noqa: E731
                args = (one(states), cmd[0], keys[0])
            else:
                call = jax.vmap(lambda st, u, k, fn=fn: fn(params, st, u, key=k))
                args = (states, cmd, keys)
            cases.append((f"world {name}, {n_envs} x 4 sliders", call, args))
    for name, fn, args in cases:
        lower_s, compile_s, compile_cpu, kb, opt_kb, run, run_cpu = compile_cost(fn, *args)
        print(f"{name:>44} | {lower_s:7.2f} | {compile_s:9.2f} | {compile_cpu:13.2f} | {kb:7.0f} | {opt_kb:10.0f} | {run * 1e3:8.3f} | {run_cpu * 1e3:10.3f}")
        sys.stdout.flush()


def main(args) -> None:
    thrusters = paper_thrusters(jnp.float64)
    a = np.asarray(nominal_wrench_matrix(thrusters))
    w = np.asarray(default_weights(a))
    if args.warm:
        warm_table(a)
        return
    if args.compile:
        print(f"machine: {os.cpu_count()}-core CPU, {_cpu_name()}; jax {jax.__version__}; load average {os.getloadavg()[0]:.1f}")
        compile_table(a, random_problems(a, 0.7, w, 4096, seed=SEED))
        return
    probs = random_problems(a, 0.7, w, 65_536, seed=SEED)
    batches = (256, 4096) if args.quick else (1, 16, 256, 4096, 65_536, 1_000_000)
    sharding = None
    if len(jax.devices()) > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        sharding = NamedSharding(Mesh(np.array(jax.devices()), ("batch",)), PartitionSpec("batch"))

    print(f"machine: {os.cpu_count()}-core CPU, {_cpu_name()}; jax {jax.__version__}, "
          f"{len(jax.devices())} device(s); load average {os.getloadavg()[0]:.1f}")
    count = 200 if args.quick else args.piqp_count
    qp_rate, ref_rate, qp_cpu_rate = piqp_rates(a, w, probs, count)
    print(f"piqp QP  (qpsolvers, paper's QP, default tolerances, {count} reachable): {qp_rate:10.0f} solves/s")
    print(f"piqp ref (solve_reference, two-phase, tight tolerances, {count} mixed):   {ref_rate:10.0f} solves/s")
    print(f"piqp QP by CPU time (the column 'cpu x QP'; load-independent):            {qp_cpu_rate:10.0f} solves/s")
    print()
    configs = [("float32", jnp.float32, {}), ("float64", jnp.float64, {}), ("float64 fast", jnp.float64, PAPER_FAST_F64)]
    print(f"{'batch':>9} | {'dtype':>12} | {'compile s':>9} | {'solves/s':>12} | {'x piqp QP':>9} | {'x piqp ref':>10} | {'cpu x QP':>8}")
    print("-" * 87)
    headline = None
    for batch in batches:
        for name, dtype, kwargs in configs:
            repeats = 2 if batch >= 1_000_000 else (3 if args.quick else 7)
            compile_s, rate, cpu_rate = jax_rate(a, probs, batch, dtype, repeats, sharding, kwargs)
            print(f"{batch:>9} | {name:>12} | {compile_s:9.2f} | {rate:12.0f} | {rate / qp_rate:9.1f} | {rate / ref_rate:10.1f} | {cpu_rate / qp_cpu_rate:8.1f}")
            if batch == 4096 and name == "float32":
                headline = (rate / qp_rate, cpu_rate / qp_cpu_rate)
        sys.stdout.flush()
    if headline is not None:
        print(f"\nheadline (issue 15): float32 batch 4096 / qpsolvers+piqp loop of the paper's QP = {headline[0]:.1f}x wall clock, "
              f"{headline[1]:.1f}x CPU time (target >= 100x)")


if __name__ == "__main__":
    main(ARGS)
