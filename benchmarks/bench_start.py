"""Import to the first ``ParallelEnv.step``, as a new user sees it: each line a
fresh Python process (issue 15: <= 3 s with a warm cache, <= 10 s cold).

    python benchmarks/bench_start.py                    # 1 cold + 3 warm starts
    python benchmarks/bench_start.py --warm 5 --cold 0  # reuse the cache dir
    python benchmarks/bench_start.py --scenario docking_v1 --mode duty
    python benchmarks/bench_start.py --cold 0 --warm 4 --against /tmp/old  # A, B, A, B, ...
    python benchmarks/bench_start.py --cold 3 --warm 0 --against /tmp/old  # cold A, B, A, B, ...

Each child process runs::

    import formation
    env = formation.parallel_env(scenario=..., action_mode=...)
    env.reset(seed=0)
    env.step({a: zeros for a in env.agents})

and reports wall clock (``time.perf_counter`` from the interpreter's start,
so Python's own start-up is counted) and this process's CPU time (user +
system, ``os.times``, children excluded) at each stage. "to step s" is the
wall clock from the child's launch to its first step's return, the figure a
user waits for; "wall s" and "CPU s" are the whole process, its exit
included (where the adapter writes the step's persistent-cache entry after
that first step, a cold start's exit waits for the write). "cold" runs get an
empty cache directory (``FORMATION_CACHE_DIR``); "warm" runs reuse the one the
first run filled (the executable store, ``formation.executables``, is in that
directory too; ``FORMATION_EXECUTABLE_STORE=off`` in the environment turns it
off in the children). ``--against REPO`` alternates each start with one of
another checkout, in fresh processes (cold ones each in a new directory,
warm ones sharing the warm directory). The load average is printed beside each line: wall clock
on a shared machine is inflated by the other jobs, CPU time much less.
Timings are printed, never asserted.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The child: stage marks from the interpreter's start (``-X importtime`` is not
#: used: it inflates what it measures).
CHILD = r"""
import os, sys, time, json
t0 = time.perf_counter()
def cpu():
    t = os.times()
    return t.user + t.system
marks = [("start", 0.0, cpu())]
def mark(name):
    marks.append((name, time.perf_counter() - t0, cpu()))
import numpy as np
import formation
mark("import")
env = formation.parallel_env(scenario=sys.argv[1], action_mode=sys.argv[2])
mark("constructor")
env.reset(seed=0)
mark("reset")
acts = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents} if sys.argv[2] != "motion" else {a: 0 for a in env.agents}
env.step(acts)
mark("step")
json.dump({"marks": marks, "step_epoch": time.time(), "load": os.getloadavg()[0]}, sys.stdout)
"""


def run_child(scenario: str, mode: str, cache: str, repo: Path = ROOT) -> dict:
    env = dict(os.environ, FORMATION_CACHE_DIR=cache)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    # Python's start-up is part of what a user waits for: time the whole child too.
    before = os.times()
    launch = time.time()
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CHILD, scenario, mode], env=env, cwd=repo, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t
    after = os.times()
    if out.returncode != 0:
        raise SystemExit(f"child failed (rc {out.returncode}):\n{out.stderr[-3000:]}")
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["process_wall_s"] = wall
    res["to_step_s"] = res["step_epoch"] - launch
    res["process_cpu_s"] = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return res


def row(kind: str, res: dict) -> list:
    marks = res["marks"]
    stages = []
    for (_, _, c0), (_, _, c1) in itertools.pairwise(marks):
        stages.append(f"{c1 - c0:.2f}")
    return [kind, f"{res['to_step_s']:.2f}", f"{res['process_wall_s']:.2f}", f"{res['process_cpu_s']:.2f}", " / ".join(stages), f"{res['load']:.1f}"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="rendezvous_v1")
    p.add_argument("--mode", default="wrench")
    p.add_argument("--cold", type=int, default=1, help="cold starts, each with an empty cache directory")
    p.add_argument("--warm", type=int, default=3, help="warm starts (after one filling run if --cold 0 and the directory is new)")
    p.add_argument("--cache", default=None, help="cache directory for the warm runs (default: a new temporary one)")
    p.add_argument("--repo", type=Path, default=ROOT, help="checkout whose formation the children import (default: this one)")
    p.add_argument("--against", type=Path, default=None, help="another checkout: each start alternates with one of it")
    args = p.parse_args()
    repos = [args.repo] + ([args.against] if args.against else [])

    rows = []
    with tempfile.TemporaryDirectory(prefix="formation-start-") as tmp:
        warm_dir = args.cache or os.path.join(tmp, "warm")
        for i in range(args.cold):
            for j, repo in enumerate(repos):
                # The first cold run fills the warm runs' directory. Not a rename
                # afterwards: JAX's cache key holds the directory's path (through an
                # XLA option it derives from it), so moved entries are never hit.
                first = i == 0 and j == 0 and args.cache is None
                cold_dir = warm_dir if first else os.path.join(tmp, f"cold{i}-{j}")
                rows.append([str(repo)] * (len(repos) > 1) + row("cold", run_child(args.scenario, args.mode, cold_dir, repo)))
        # Both checkouts share the warm directory: the same programs have the
        # same persistent-cache keys (a checkout without the executable store
        # does not read its index).
        if not Path(warm_dir).exists():
            run_child(args.scenario, args.mode, warm_dir, args.repo)
        for _ in range(args.warm):
            for repo in repos:
                rows.append([str(repo)] * (len(repos) > 1) + row("warm", run_child(args.scenario, args.mode, warm_dir, repo)))
        if len(repos) > 1:
            rows = [r if len(r) == 7 else ["", *r] for r in rows]

    print(f"{', '.join(map(str, repos))}: {args.scenario}, action_mode={args.mode}; {os.cpu_count()} cores; python {sys.version.split()[0]}")
    headers = ["checkout"] * (len(repos) > 1) + ["cache", "to step s", "wall s", "CPU s", "CPU s: import / constructor / reset / step", "load"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(headers, widths)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print("| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |")


if __name__ == "__main__":
    main()
