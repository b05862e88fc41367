"""Environment benchmarks: PettingZoo step latency beside MPE2, and the
functional env's throughput against batch size.

    python benchmarks/bench_env.py                     # both tables
    python benchmarks/bench_env.py --sizes 1,64,1024 --steps 20 --scenario rendezvous_v1

Table 1: microseconds per ``ParallelEnv.step``, wall clock and the process's
CPU time (median of repeats, fixed actions, resets included when an episode
ends; the load average is printed beside: on a shared machine CPU time is the
steadier figure) for formation scenarios and
MPE2's ``simple_spread`` (``_v4`` in MPE2 1.2, ``_v3`` before; 3 agents;
skipped, and said so, if ``mpe2`` is not installed), in the same run. One
formation step is 0.5 s of simulated time: 50 RK4 substeps per agent, PWM,
air, contacts, sensing and (wrench mode) one allocation, in one device call;
one MPE2 step is one Euler step. Every table runs with the dispatch a script
gets that builds its env first: JAX's CPU programs on the calling thread
(:func:`formation.env.dispatch.prefer_sync_for_envs`, the adapter's default);
``--async-dispatch`` keeps JAX's default pool hand-off instead
(``FORMATION_CPU_DISPATCH=async``); the first line says which dispatch ran.

Table 2: environment-steps and agent-control-steps per second of
``jax.jit(jax.vmap(env.step))`` inside a ``lax.scan`` of ``--steps`` steps
(auto-reset on), for each batch size.

Table 3 (``--sb3``): SB3 vector envs over the same scenario and number of
environments, in the same run: the batched ``FormationVecEnv`` (one jitted
call per step for every environment) against SuperSuit's vectorization of
the PettingZoo env (``policies/train_sb3.make_vec_env``: one adapter step per
copy). Agent-steps/s of the bare vector env (random actions, after a warm-up)
and of SB3 PPO learning through it (``--sb3-ppo-steps`` timesteps, rollout and
update included, after one warm-up rollout and update), and the ratio. The two
paths are built side by side and timed alternated (SuperSuit, ours, SuperSuit,
ours: ``--sb3-repeats``), so both see the same load; the load average is
printed. Both paths run the same PPO configuration (``--sb3-n-steps``,
``--sb3-batch``, ``--sb3-epochs``; SB3's ``MlpPolicy``) with the same torch
thread count (``--torch-threads``, default 1: on a shared 2-core machine
torch's two intra-op threads wait on each other at every op, which made each
small matmul take milliseconds; ``--torch-threads-update`` sets another count
for PPO's update alone, on both paths; ``docs/env.md``, "SB3 benchmark"). The
PPO column's update share and env-step share (time in the vector env's
``step_wait``) are printed beside it, SB3's own time per agent-step (PPO's
time outside the env step, the same work on both paths) and the ratio a free
batched env step would give; and PPO's agent-steps per
CPU-second of the process (load-independent). Timings never asserted (tests
don't).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def time_parallel(env, actions_fn, n_steps: int, repeats: int) -> tuple[float, float]:
    """Median microseconds per step over ``repeats`` blocks of ``n_steps``:
    ``(wall clock, CPU time of the process)``."""
    env.reset(seed=0)
    for _ in range(20):  # compile and warm up
        if not env.agents:
            env.reset()
        env.step(actions_fn(env))
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n_steps):
            if not env.agents:
                env.reset()
            env.step(actions_fn(env))
        walls.append((time.perf_counter() - t0) / n_steps * 1e6)
        cpus.append((time.process_time() - c0) / n_steps * 1e6)
    return statistics.median(walls), statistics.median(cpus)


def bench_pettingzoo(scenarios, n_steps: int, repeats: int) -> list[tuple[str, int, float, float]]:
    import numpy as np

    from formation.env import parallel_env

    rows = []
    for name in scenarios:
        for mode in ("wrench", "motion"):
            env = parallel_env(scenario=name, action_mode=mode)
            fixed = {a: (np.full(3, 0.3, np.float32) if mode == "wrench" else 0) for a in env.possible_agents}
            us = time_parallel(env, lambda e: {a: fixed[a] for a in e.agents}, n_steps, repeats)
            rows.append((f"formation {name} ({mode})", len(env.possible_agents), *us))
    spread = _mpe2_spread()
    if spread is None:
        rows.append(("mpe2 simple_spread: SKIPPED (pip install mpe2)", 0, float("nan"), float("nan")))
        return rows
    name, module = spread
    env = module.parallel_env(max_cycles=25)
    env.reset(seed=0)
    fixed = {a: env.action_space(a).sample() for a in env.possible_agents}
    us = time_parallel(env, lambda e: {a: fixed[a] for a in e.agents}, n_steps, repeats)
    rows.append((f"mpe2 {name}", len(env.possible_agents), *us))
    return rows


def _mpe2_spread():
    """MPE2's simple_spread, whichever version it ships (1.2 has ``simple_spread_v4``,
    1.1 ``simple_spread_v3``): ``(name, module)``, or ``None`` without mpe2."""
    import importlib

    for name in ("simple_spread_v4", "simple_spread_v3"):
        try:
            return name, importlib.import_module(f"mpe2.{name}")
        except ImportError:
            continue
    return None


def bench_functional(scenario: str, sizes, n_steps: int, repeats: int) -> list[tuple[int, float, float, float]]:
    import jax
    import jax.numpy as jnp

    from formation.env import AutoReset, FormationEnv, make_config

    env = AutoReset(FormationEnv(scenario, make_config()))
    a = env.n_agents
    rows = []
    for b in sizes:
        reset = jax.jit(jax.vmap(env.reset))

        def run(state, key):
            def body(state, k):
                act = jnp.full((b, a, 3), 0.3, jnp.float32)
                _, state, rew, *_ = jax.vmap(env.step)(jax.random.split(k, b), state, act)
                return state, jnp.sum(rew)

            return jax.lax.scan(body, state, jax.random.split(key, n_steps))

        run = jax.jit(run)
        _, state = reset(jax.random.split(jax.random.PRNGKey(0), b))
        t0 = time.perf_counter()
        state, _ = jax.block_until_ready(run(state, jax.random.PRNGKey(1)))
        compile_s = time.perf_counter() - t0
        times = []
        for r in range(repeats):
            t0 = time.perf_counter()
            state, _ = jax.block_until_ready(run(state, jax.random.PRNGKey(2 + r)))
            times.append(time.perf_counter() - t0)
        dt = statistics.median(times)
        rows.append((b, b * n_steps / dt, b * a * n_steps / dt, compile_s))
    return rows


def _actions_fn(vec):
    import numpy as np

    rng, space = np.random.default_rng(0), vec.action_space
    if hasattr(space, "n"):
        return lambda: rng.integers(0, space.n, vec.num_envs)
    return lambda: rng.uniform(space.low, space.high, (vec.num_envs,) + space.shape).astype(np.float32)


def _time_vec(vec, actions, n_steps: int) -> tuple[int, float, float]:
    """``(agent-steps, wall s, CPU s)`` of ``n_steps`` vector-env steps under
    random actions (the env already reset and warm)."""
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n_steps):
        vec.step(actions())
    return vec.num_envs * n_steps, time.perf_counter() - t0, time.process_time() - c0


def _ppo(vec, ppo: dict, update_threads: int = 0):
    """SB3 PPO over ``vec`` (under ``VecMonitor``), warm: one rollout and
    update already run (compiles, allocations). Its ``train`` is timed into
    ``model.update_s`` (and run on ``update_threads`` torch threads if given:
    what an SB3 callback's ``_on_rollout_end`` / ``_on_rollout_start`` would
    set and restore), and the vector env's ``step_wait`` (the env step as SB3
    waits for it) into ``model.env_s``."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    model = PPO("MlpPolicy", VecMonitor(vec), verbose=0, device="cpu", **ppo)  # no seed: SuperSuit's ConcatVecEnv has no seed()
    model.learn(total_timesteps=ppo["n_steps"] * vec.num_envs)
    train, step_wait = model.train, vec.step_wait
    model.update_s = model.env_s = 0.0

    def timed_train():
        rollout_threads = torch.get_num_threads()
        if update_threads:
            torch.set_num_threads(update_threads)
        t0 = time.perf_counter()
        try:
            train()
        finally:
            model.update_s += time.perf_counter() - t0
            torch.set_num_threads(rollout_threads)

    def timed_step_wait():
        t0 = time.perf_counter()
        out = step_wait()
        model.env_s += time.perf_counter() - t0
        return out

    model.train = timed_train
    vec.step_wait = timed_step_wait  # VecMonitor calls its venv's step_wait
    return model


def _time_ppo(model, timesteps: int) -> tuple[int, float, float]:
    """``(timesteps, wall s, CPU s)`` of ``PPO.learn`` (rollout and update)."""
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=timesteps, reset_num_timesteps=False)
    return timesteps, time.perf_counter() - t0, time.process_time() - c0


def bench_sb3(
    scenario: str, mode: str, n_envs: int, n_steps: int, ppo_steps: int, ppo: dict, repeats: int = 2, update_threads: int = 0
) -> list[tuple]:
    """Both vector envs built side by side and timed alternated (SuperSuit,
    ours, SuperSuit, ours, ... ``repeats`` times each), first bare stepping,
    then PPO: each path's totals over its repeats."""
    from formation.env.sb3_vec import FormationVecEnv
    from policies.train_sb3 import make_vec_env

    names = ("SuperSuit over the PettingZoo env", "FormationVecEnv (batched, one jitted call)")
    vecs = [make_vec_env(scenario, mode, n_envs)[0], FormationVecEnv(scenario, n_envs, action_mode=mode)]
    steps = [max(n_steps // 10, 20), n_steps]  # SuperSuit is ~20x slower: fewer steps, similar seconds
    acts = [_actions_fn(v) for v in vecs]
    env_tot = [[0, 0.0, 0.0], [0, 0.0, 0.0]]
    for v, a in zip(vecs, acts):
        v.reset()
        _time_vec(v, a, 5)  # compile and warm up
    for _ in range(repeats):
        for i, (v, a) in enumerate(zip(vecs, acts)):
            env_tot[i] = [x + y for x, y in zip(env_tot[i], _time_vec(v, a, steps[i]))]
    ppo_tot = [[0, 0.0, 0.0], [0, 0.0, 0.0]]
    models = [_ppo(v, ppo, update_threads) for v in vecs] if ppo_steps else []
    for _ in range(repeats if ppo_steps else 0):
        for i, m in enumerate(models):
            ppo_tot[i] = [x + y for x, y in zip(ppo_tot[i], _time_ppo(m, ppo_steps))]
    rows = []
    for i, v in enumerate(vecs):
        (n, w, c), (pn, pw, pc) = env_tot[i], ppo_tot[i]
        share = models[i].update_s / pw if models else float("nan")
        env_share = models[i].env_s / pw if models else float("nan")
        rate = (lambda a, b: a / b if b else float("nan"))
        rows.append((names[i], v.num_envs, rate(n, w), rate(pn, pw), share, env_share, rate(n, c), rate(pn, pc)))
        v.close()
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", default="goto_v1,docking_v1,rendezvous_v1", help="PettingZoo table: formation scenarios")
    p.add_argument("--pz-steps", type=int, default=500)
    p.add_argument("--scenario", default="rendezvous_v1", help="functional table: the scenario")
    p.add_argument("--sizes", default="1,4,16,64,256,1024,4096")
    p.add_argument("--steps", type=int, default=20, help="functional table: steps per timed scan")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--skip-pettingzoo", action="store_true")
    p.add_argument("--skip-functional", action="store_true")
    p.add_argument(
        "--async-dispatch",
        action="store_true",
        help="FORMATION_CPU_DISPATCH=async: JAX's default launch on a pool thread, not the adapter's synchronous choice (every table; docs/env.md)",
    )
    p.add_argument("--sb3", action="store_true", help="table 3: SB3 vector envs (needs stable-baselines3, supersuit)")
    p.add_argument("--sb3-scenario", default="rendezvous_v1")
    p.add_argument("--sb3-mode", default="wrench")
    p.add_argument("--sb3-envs", type=int, default=1024, help="environments in each vector env (x agents = sub-environments)")
    p.add_argument("--sb3-steps", type=int, default=50, help="vector-env steps timed (SuperSuit: a tenth, at least 20)")
    p.add_argument("--sb3-ppo-steps", type=int, default=0, help="PPO timesteps timed per path and repeat (0: skip the PPO column)")
    p.add_argument("--sb3-repeats", type=int, default=2, help="alternated timings of each path (SuperSuit, ours, SuperSuit, ours, ...)")
    p.add_argument("--sb3-n-steps", type=int, default=16, help="PPO n_steps (rollout length per sub-environment), both paths")
    p.add_argument("--sb3-batch", type=int, default=4096, help="PPO batch_size, both paths")
    p.add_argument("--sb3-epochs", type=int, default=2, help="PPO n_epochs, both paths")
    p.add_argument("--torch-threads", type=int, default=1, help="torch.set_num_threads for both paths (0: torch's default)")
    p.add_argument("--torch-threads-update", type=int, default=0, help="torch threads during PPO's update only, both paths (0: as --torch-threads)")
    args = p.parse_args(argv)

    if args.async_dispatch:
        os.environ["FORMATION_CPU_DISPATCH"] = "async"
    from formation.env.dispatch import prefer_sync_for_envs

    prefer_sync_for_envs()  # what the first parallel_env() of a script does, before JAX starts here
    import jax

    dispatch = "async" if jax.config.read("jax_cpu_enable_async_dispatch") else "sync"
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; float32; CPU dispatch {dispatch}")
    if not args.skip_pettingzoo:
        load0 = os.getloadavg()[0]
        rows = bench_pettingzoo(args.scenarios.split(","), args.pz_steps, args.repeats)
        print(f"\nPettingZoo ParallelEnv.step latency (median of repeats; load average {load0:.1f} -> {os.getloadavg()[0]:.1f})")
        print(f"{'environment':58s} {'agents':>6s} {'us/step':>10s} {'CPU us/step':>12s}")
        for name, n, us, cpu in rows:
            print(f"{name:58s} {n:6d} {us:10.1f} {cpu:12.1f}")
    if not args.skip_functional:
        sizes = [int(s) for s in args.sizes.split(",")]
        rows = bench_functional(args.scenario, sizes, args.steps, args.repeats)
        print(f"\nFunctional env ({args.scenario}, wrench mode, auto-reset): jit(vmap(step)) in lax.scan of {args.steps} steps")
        print(f"{'batch':>6s} {'env-steps/s':>12s} {'agent-steps/s':>14s} {'agent-substeps/s':>17s} {'compile s':>10s}")
        for b, es, ags, comp in rows:
            print(f"{b:6d} {es:12.0f} {ags:14.0f} {ags * 50:17.3g} {comp:10.1f}")
    if args.sb3:
        import torch

        if args.torch_threads:
            torch.set_num_threads(args.torch_threads)
        ppo = {"n_steps": args.sb3_n_steps, "batch_size": args.sb3_batch, "n_epochs": args.sb3_epochs}
        load0 = os.getloadavg()
        rows = bench_sb3(
            args.sb3_scenario, args.sb3_mode, args.sb3_envs, args.sb3_steps, args.sb3_ppo_steps, ppo, args.sb3_repeats, args.torch_threads_update
        )
        load = lambda xs: ", ".join(f"{x:.1f}" for x in xs)  # noqa: E731
        print(f"\nload average (1, 5, 15 min): before {load(load0)}, after {load(os.getloadavg())}; {os.cpu_count()} CPUs")
        print(f"SB3 vector envs ({args.sb3_scenario}, {args.sb3_mode} mode, {args.sb3_envs} environments), agent-steps/s, same run")
        update_threads = args.torch_threads_update or torch.get_num_threads()
        print(f"PPO (both paths): MlpPolicy, {ppo}, {args.sb3_ppo_steps} timesteps timed; torch threads {torch.get_num_threads()}, {update_threads} in the update")
        print("per s: wall clock; per CPU-s: the process's CPU time (every thread), steadier under load;")
        print("update / env share: of PPO's wall time, in SB3's train() / waiting in the vector env's step_wait")
        head = ("env step/s", "PPO learn/s", "update share", "env share", "env per CPU-s", "PPO per CPU-s")
        print(f"{'vector env':46s} {'sub-envs':>8s} " + " ".join(f"{h:>13s}" for h in head))
        for name, n, env_rate, ppo_rate, share, env_share, env_cpu, ppo_cpu in rows:
            print(f"{name:46s} {n:8d} {env_rate:13.0f} {ppo_rate:13.0f} {share:13.0%} {env_share:13.0%} {env_cpu:13.0f} {ppo_cpu:13.0f}")
        a, b = rows
        ratio = [b[k] / a[k] for k in (2, 3)] + [float("nan")] * 2 + [b[k] / a[k] for k in (6, 7)]
        print(f"{'ratio (batched / SuperSuit)':46s} {'':8s} " + " ".join("" .rjust(13) if r != r else f"{r:12.1f}x" for r in ratio))
        if args.sb3_ppo_steps:
            # SB3's own time per agent-step (PPO's time outside the env step: the
            # update, the policy's forward, buffers, wrappers), paid on both paths;
            # SuperSuit's whole PPO time over ours outside the env step is the
            # ratio with a free batched env step.
            own = [1e6 * (1.0 - r[5]) / r[3] for r in rows]
            print(f"SB3's own us per agent-step (PPO outside the env step): SuperSuit path {own[0]:.1f}, batched path {own[1]:.1f};"
                  f" the ratio with a free batched env step would be {1e6 / a[3] / own[1]:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
