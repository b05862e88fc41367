"""Throughput of the batched JAX allocator against a qpsolvers + piqp loop.

Prints one table: solves per second against batch size, float32 and float64,
beside piqp solving the same problems one at a time (timed on a subset), and the
ratio. Compile time (first call) is reported apart and excluded from the rates;
every timing ends with ``block_until_ready``; a rate is the best of several runs.

    python benchmarks/bench_allocation.py            # full table, up to 1,000,000
    python benchmarks/bench_allocation.py --quick    # small batches, fewer repeats
    python benchmarks/bench_allocation.py --host-devices 2   # shard over 2 CPU devices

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
    p.add_argument("--quick", action="store_true", help="batches up to 4096, fewer repeats")
    p.add_argument("--host-devices", type=int, default=1, help="shard the batch over this many CPU devices")
    p.add_argument("--piqp-count", type=int, default=1000, help="problems in the piqp subset")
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
    """(paper-QP rate, reference rate) in solves per second, one problem at a time."""
    n = a.shape[1]
    reach = np.where(probs.reachable)[0][:count]
    t = time.perf_counter()
    for i in reach:
        qpsolvers.solve_qp(np.eye(n), np.zeros(n), A=a, b=probs.b[i], lb=probs.lb[i], ub=probs.ub[i], solver="piqp")
    qp_rate = len(reach) / (time.perf_counter() - t)
    idx = np.arange(min(count, len(probs.b)))
    idx = np.concatenate([idx[: len(idx) // 2], len(probs.b) - 1 - idx[: len(idx) - len(idx) // 2]])  # both halves
    t = time.perf_counter()
    for i in idx:
        solve_reference(a, probs.b[i], probs.lb[i], probs.ub[i], weights=w)
    ref_rate = len(idx) / (time.perf_counter() - t)
    return qp_rate, ref_rate


def jax_rate(a, probs, batch, dtype, repeats, sharding, kwargs):
    """(compile seconds, solves per second) for one batch size."""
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
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn(*args).block_until_ready()
        best = min(best, time.perf_counter() - t)
    return compile_s, batch / best


def main(args) -> None:
    thrusters = paper_thrusters(jnp.float64)
    a = np.asarray(nominal_wrench_matrix(thrusters))
    w = np.asarray(default_weights(a))
    probs = random_problems(a, 0.7, w, 65_536, seed=SEED)
    batches = (1, 16, 256, 4096) if args.quick else (1, 16, 256, 4096, 65_536, 1_000_000)
    sharding = None
    if len(jax.devices()) > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        sharding = NamedSharding(Mesh(np.array(jax.devices()), ("batch",)), PartitionSpec("batch"))

    print(f"machine: {os.cpu_count()}-core CPU, {_cpu_name()}; jax {jax.__version__}, "
          f"{len(jax.devices())} device(s); load average {os.getloadavg()[0]:.1f}")
    count = 200 if args.quick else args.piqp_count
    qp_rate, ref_rate = piqp_rates(a, w, probs, count)
    print(f"piqp QP  (qpsolvers, paper's QP, default tolerances, {count} reachable): {qp_rate:10.0f} solves/s")
    print(f"piqp ref (solve_reference, two-phase, tight tolerances, {count} mixed):   {ref_rate:10.0f} solves/s")
    print()
    configs = [("float32", jnp.float32, {}), ("float64", jnp.float64, {}), ("float64 fast", jnp.float64, PAPER_FAST_F64)]
    print(f"{'batch':>9} | {'dtype':>12} | {'compile s':>9} | {'solves/s':>12} | {'x piqp QP':>9} | {'x piqp ref':>10}")
    print("-" * 76)
    headline = None
    for batch in batches:
        for name, dtype, kwargs in configs:
            repeats = 2 if batch >= 1_000_000 else (3 if args.quick else 7)
            compile_s, rate = jax_rate(a, probs, batch, dtype, repeats, sharding, kwargs)
            print(f"{batch:>9} | {name:>12} | {compile_s:9.2f} | {rate:12.0f} | {rate / qp_rate:9.1f} | {rate / ref_rate:10.1f}")
            if batch == 4096 and name == "float32":
                headline = rate / qp_rate
        sys.stdout.flush()
    if headline is not None:
        print(f"\nheadline (issue 15): float32 batch 4096 / qpsolvers+piqp loop of the paper's QP = {headline:.1f}x (target >= 100x)")


if __name__ == "__main__":
    main(ARGS)
