"""Throughput of the multi-agent world against two bare RK4 kernels.

Side by side in one process, for (environments x agents per table) of
1x1, 256x4, 4096x4 and 1024x32 (``--grid`` to change), float32, parameters
shared across environments, states drawn as on a table (a grid of positions,
headings uniform over [-pi, pi], velocities N(0, 0.3) m/s), a rollout of
control steps in ``lax.scan``, compile excluded (one warm-up call), best of
``--repeats`` wall-clock runs, every timing ending with ``block_until_ready``:

* ``world``: ``formation.world.step`` vmapped over environments (PWM, air,
  noise, grounding, contacts, edges: the whole model), the jitted rollout
  flown by ``formation.world.in_pieces`` (the batch in ``k`` equal pieces at
  once from ``k`` threads, ``k`` up to ``--pieces``, default the usable CPUs:
  what a user of the batched world calls), and beside it the same rollout
  called whole ("one program"); each table has its own keys, so both give
  the same values (to float32 rounding: the contact work's compaction
  depends on the batch, ``formation.world.pieces``);
* kernel **a**: RK4 of the same equations on six separate ``(n,)`` arrays
  (structure of arrays, inertial velocities), a constant body wrench, cos/sin
  of the heading at every RK4 stage;
* kernel **b**, the ceiling: the same, with the heading's cos/sin carried and
  rotated by each stage's small angle (5th-order series, exact to float32),
  recomputed from the heading once per control step;
* VMAS ``navigation`` (agent-steps/s, one physics step each) if ``vmas`` is
  importable: the fastest of one environment of all the envs and ``k`` of
  ``envs / k`` stepped at once from ``k`` threads, each with torch's default
  intra-op threads and with one; for tables of up to ``VMAS_MAX_AGENTS``
  (``-`` above: navigation's reset does not place 32 agents).

The kernels are timed whole and in pieces, the faster counting. Every
timed call of a row (the world's two, the kernels' six) is timed in one
alternation, each once per repeat, so that the ratios compare the same
stretches of the machine (this VM's rates move 1.5x between stretches; timed
one after the other, the world and the ceiling could each catch a
different one).

The headline is ``world / ceiling`` in agent-substeps/s. ``--scaling`` adds a
table of agents per table (4, 32, 256; tables grown to keep the density),
"apart" (random velocities and commands) and "in reach" (pairs at rest
within the contact reach: the contact work runs every substep), each with
the share of the substep spent on contacts (against the same rollout traced
with the contact gate closed), in CPU time, and how often the broad phase
falls back to all pairs over a random rollout of 256 sliders per table.

Usage: ``python benchmarks/bench_world.py [--steps N] [--repeats R] [--grid 256x4,...] [--pieces K] [--scaling]``
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import machine  # noqa: E402
from world_kernels import SUBSTEPS, kernel_a, kernel_b  # noqa: E402

from formation.world import default_pieces, default_world_params, in_pieces, initial_world_state, step  # noqa: E402
from formation.world.pieces import split_count  # noqa: E402

GRID = ((1, 1), (256, 4), (4096, 4), (1024, 32))


def table_states(n_envs: int, n_agents: int, rng: np.random.Generator, size_m: float = 4.0, touching: bool = False):
    """``(E, A, 6)`` states as on a table: a grid of positions, headings over
    [-pi, pi], body velocities N(0, 0.3). ``touching``: agents in pairs whose
    discs (0.35 m) are within the contact reach but not overlapping."""
    side = math.ceil(math.sqrt(n_agents))
    spacing = size_m / (side + 1)
    g = np.array([((i % side) + 1, (i // side) + 1) for i in range(n_agents)], float) * spacing
    if touching:
        g[1::2, 0] = g[0::2, 0][: len(g[1::2])] + 0.35 * (1.0 + 5e-5)
        g[1::2, 1] = g[0::2, 1][: len(g[1::2])]
    s = np.zeros((n_envs, n_agents, 6))
    s[..., :2] = g
    s[..., 2] = rng.uniform(-np.pi, np.pi, (n_envs, n_agents))
    if not touching:
        s[..., 3:5] = rng.normal(0, 0.3, (n_envs, n_agents, 2))
    return s


def best_times_of(calls, repeats: int) -> list[float]:
    """Best wall-clock time of each ``(fn, args)`` of ``calls``, all timed
    alternately, one call of each per repeat (one warm-up call each first:
    compile excluded): every call sees the same stretches of the machine."""
    for fn, args in calls:
        jax.block_until_ready(fn(*args))
    best = [float("inf")] * len(calls)
    for _ in range(repeats):
        for i, (fn, args) in enumerate(calls):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def world_calls(n_envs, n_agents, n_steps, *, size_m=4.0, touching=False, pieces=None) -> list:
    """The world's two timed calls, ``(fn, args)``: the rollout flown by
    ``formation.world.in_pieces`` (``pieces`` from as many threads, default
    the usable CPUs; what a user of the batched world calls), and the same
    rollout called whole (one program). Each table's keys are its own (split
    per control step inside the rollout), so the two give the same values
    (to float32 rounding, ``formation.world.pieces``). Each runs ``n_envs x
    n_agents x n_steps x SUBSTEPS`` agent-substeps."""
    params = default_world_params(n_agents, size_m=(size_m, size_m))
    rng = np.random.default_rng(0)
    states = jnp.asarray(table_states(n_envs, n_agents, rng, size_m, touching), jnp.float32)
    state = jax.vmap(lambda s: initial_world_state(params, s, 200.0))(states)
    if touching:  # at rest: keep the pairs in reach for the whole rollout
        command = jnp.zeros((n_envs, n_agents, 8), jnp.float32)
    else:
        command = jnp.asarray(rng.uniform(0, 0.7, (n_envs, n_agents, 8)), jnp.float32)
    batched = jax.vmap(lambda s, c, k: step(params, s, c, key=k)[0])

    @jax.jit
    def rollout(state, command, keys):
        def body(carry, _):
            s, ks = carry
            ks = jax.vmap(jax.random.split)(ks)  # (E, 2): the next keys, this step's
            return (batched(s, command, ks[:, 1]), ks[:, 0]), None

        return jax.lax.scan(body, (state, keys), None, length=n_steps)[0][0]

    keys = jax.random.split(jax.random.key(0), n_envs)
    return [(in_pieces(rollout, pieces), (state, command, keys)), (rollout, (state, command, keys))]


def _kernel_inputs(n, rng):
    s = table_states(1, n, rng).reshape(n, 6) if n > 0 else None
    w = rng.normal(0, 0.5, (n, 3))
    th = s[:, 2]
    vx = np.cos(th) * s[:, 3] - np.sin(th) * s[:, 4]
    vy = np.sin(th) * s[:, 3] + np.cos(th) * s[:, 4]
    z = tuple(jnp.asarray(v, jnp.float32) for v in (s[:, 0], s[:, 1], th, vx, vy, s[:, 5]))
    return z, tuple(jnp.asarray(w[:, i], jnp.float32) for i in range(3))


def kernel_calls(kernel, n, n_steps, shape=None, pieces=None) -> list:
    """A bare kernel's two timed calls, ``(fn, args)``, over ``n`` sliders,
    its arrays of ``shape`` (default flat ``(n,)``; the world's ``(envs,
    agents)`` runs at half speed at 4 agents: a minor dimension of 4 fills
    half an AVX2 register): whole, and flown in pieces as the world. Each
    runs ``n x n_steps x SUBSTEPS`` agent-substeps."""
    z, w = _kernel_inputs(n, np.random.default_rng(1))
    if shape is not None:
        z, w = (tuple(v.reshape(shape) for v in group) for group in (z, w))
    fn = jax.jit(lambda z, w: kernel(z, w, n_steps))
    return [(fn, (z, w)), (in_pieces(fn, pieces), (z, w))]


#: Most agents per table VMAS ``navigation`` is run with. Measured here
#: (vmas 1.5.2, 4 environments): 16 agents reset at once, 24 in 2.7 s, and 32
#: not within 60 s (its reset draws the agents' and goals' positions again
#: until they are far enough apart), so the default grid's 1,024 x 32 row
#: never finished with VMAS beside it. The issue's comparison is at 4.
VMAS_MAX_AGENTS = 16


def vmas_rate(n_envs: int, n_agents: int, n_steps: int, repeats: int = 1, pieces: int | None = None) -> tuple[float, str]:
    """Agent-steps per second of VMAS navigation (torch, CPU) and how it ran
    (``"k/tT"``): the fastest of one environment of ``n_envs`` and ``k``
    environments of ``n_envs / k`` stepped at once from ``k`` threads (``k``
    as the world's pieces; 1 when the batch does not split), each with
    torch's default intra-op threads and with one (on 2 cores torch's own
    threads were 1.15-1.2x slower under load); best of ``repeats`` runs of
    ``n_steps`` after three warm-up steps, alternated."""
    from concurrent.futures import ThreadPoolExecutor

    import torch
    import vmas

    def make(n):
        env = vmas.make_env("navigation", num_envs=n, device="cpu", n_agents=n_agents, continuous_actions=True)
        env.reset()
        actions = [torch.zeros((n, 2)) for _ in range(n_agents)]
        for _ in range(3):
            env.step(actions)
        return env, actions

    def run(env, actions):
        for _ in range(n_steps):
            env.step(actions)

    k = split_count(n_envs, pieces)
    whole = make(n_envs)
    ways = {1: lambda: run(*whole)}
    if k > 1:
        parts = [make(n_envs // k) for _ in range(k)]
        pool = ThreadPoolExecutor(k)
        ways[k] = lambda: [f.result() for f in [pool.submit(run, *p) for p in parts]]
    default_threads = torch.get_num_threads()
    torch_threads = sorted({default_threads, 1}, reverse=True)
    best = {(way, t): float("inf") for way in ways for t in torch_threads}
    try:
        for _ in range(repeats):
            for (way, t) in best:
                torch.set_num_threads(t)
                t0 = time.perf_counter()
                ways[way]()
                best[way, t] = min(best[way, t], time.perf_counter() - t0)
    finally:
        torch.set_num_threads(default_threads)
    way, t = min(best, key=best.get)
    return n_envs * n_agents * n_steps / best[way, t], f"{way}/t{t}"


# ----------------------------------------------------------- scaling table
# (the grid engineer's part: agents per table, the contact share, the
# broad phase's fallback)

SCALING = ((4, 256), (32, 32), (256, 4))  # (agents per table, envs): 1,024 sliders each


def _gate_closed(px, py, radius_m, active, group):
    """A contact gate that never opens: the timing reference "contacts off"
    (not the model: no pair is ever resolved)."""
    return jnp.zeros((), bool), None, None


def _scaling_rollout(n_envs, n_agents, n_steps, layout, contacts=True):
    """A jitted rollout (and its state) of ``n_envs`` tables of ``n_agents``
    on a table grown to the paper's density; ``layout`` "apart" (grid,
    random velocities and commands) or "reach" (pairs at rest within the
    contact reach); ``contacts=False`` traces it with the gate closed."""
    from formation.world import broadphase

    size = 4.0 * math.sqrt(n_agents / 4)
    params = default_world_params(n_agents, size_m=(size, size))
    rng = np.random.default_rng(0)
    reach = layout == "reach"
    states = jnp.asarray(table_states(n_envs, n_agents, rng, size, reach), jnp.float32)
    state = jax.vmap(lambda s: initial_world_state(params, s, 200.0))(states)
    shape = (n_envs, n_agents, 8)
    command = jnp.zeros(shape, jnp.float32) if reach else jnp.asarray(rng.uniform(0, 0.7, shape), jnp.float32)
    batched = jax.vmap(lambda s, c, k: step(params, s, c, key=k)[0])

    def rollout(state, key):
        def body(s, k):
            return batched(s, command, jax.random.split(k, n_envs)), None

        return jax.lax.scan(body, state, jax.random.split(key, n_steps))[0]

    fn = jax.jit(rollout)
    gate = broadphase.gate
    broadphase.gate = gate if contacts else _gate_closed
    try:
        jax.block_until_ready(fn(state, jax.random.key(0)))  # trace, compile, warm up
    finally:
        broadphase.gate = gate
    return fn, state


def _fallback_share(n_steps: int = 100):
    """How often all pairs run instead of the broad phase over a random
    rollout of 4 tables of 256 (the "apart" layout, sampled after each
    control step): the cells' overflow, and that of the previous 1-D
    sort-and-sweep (window 8 along an axis 0.4 rad from X)."""
    from formation.world import broadphase, cells

    a, e, size = 256, 4, 32.0
    params = default_world_params(a, size_m=(size, size))
    rng = np.random.default_rng(0)
    state = jax.vmap(lambda s: initial_world_state(params, s, 200.0))(jnp.asarray(table_states(e, a, rng, size), jnp.float32))
    command = jnp.asarray(rng.uniform(0, 0.7, (e, a, 8)), jnp.float32)
    radius = params.slider.platform.radius_m

    def overflows(s):
        px, py = s.sliders.state[:, 0], s.sliders.state[:, 1]
        u = jnp.sort(px * math.cos(0.4) + py * math.sin(0.4))
        sweep = jnp.any(u[8:] - u[:-8] < 2.0 * jnp.max(radius) * (1.0 + 1e-4))
        band, _ = broadphase._band(px, py, radius, ~s.lost, jnp.arange(a))
        return sweep, cells.pairs_of(band, cells.pair_capacity(a)).overflow

    @jax.jit
    def rollout(state, key):
        def body(s, k):
            s = jax.vmap(lambda s, c, k: step(params, s, c, key=k)[0])(s, command, jax.random.split(k, e))
            return s, jax.vmap(overflows)(s)

        return jax.lax.scan(body, state, jax.random.split(key, n_steps))[1]

    sweep, cell = (np.asarray(v) for v in rollout(state, jax.random.key(1)))
    return sweep.mean(), sweep.any(axis=1).mean(), cell.mean(), cell.any(axis=1).mean()


def scaling_table(n_steps: int, repeats: int) -> None:
    """Agent-substeps per CPU-second against agents per table, "apart" and
    "in reach", each against the same rollout with the contact gate closed
    (contact share = 1 - rate / rate without contacts); the variants of a
    row timed alternately in one process, best of ``repeats``; CPU time
    (``time.process_time``, all threads) and wall clock."""
    import os

    print()
    print(f"# scaling: {n_steps} control steps per rollout, best of {repeats}, alternated; load {os.getloadavg()[0]:.1f} at the start")
    print("| agents per table | envs | table m | as/CPU-s, apart | contact share, apart | as/CPU-s, in reach | contact share, in reach | as/s wall, apart / in reach |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|", flush=True)
    for a, e in SCALING:
        variants = {
            (layout, on): _scaling_rollout(e, a, n_steps, layout, contacts=on)
            for layout in ("apart", "reach")
            for on in (True, False)
        }
        cpu = {k: float("inf") for k in variants}
        wall = dict(cpu)
        for _ in range(repeats):
            for k, (fn, state) in variants.items():
                t0, w0 = time.process_time(), time.perf_counter()
                jax.block_until_ready(fn(state, jax.random.key(0)))
                cpu[k] = min(cpu[k], time.process_time() - t0)
                wall[k] = min(wall[k], time.perf_counter() - w0)
        n = e * a * n_steps * SUBSTEPS
        share = {layout: 1.0 - cpu[(layout, False)] / cpu[(layout, True)] for layout in ("apart", "reach")}
        print(
            f"| {a} | {e} | {4.0 * math.sqrt(a / 4):.0f} | {n / cpu[('apart', True)]:.3g} | {share['apart']:.2f} "
            f"| {n / cpu[('reach', True)]:.3g} | {share['reach']:.2f} "
            f"| {n / wall[('apart', True)]:.3g} / {n / wall[('reach', True)]:.3g} |",
            flush=True,
        )
    sweep_t, sweep_b, cell_t, cell_b = _fallback_share()
    print(
        f"# all-pairs fallback over 100 random control steps of 4 x 256 (sampled per step): cells {cell_t:.3f} of "
        f"table-steps ({cell_b:.3f} of batch steps); the 1-D sweep's test {sweep_t:.3f} ({sweep_b:.3f})"
    )
    print(f"# load {os.getloadavg()[0]:.1f} at the end", flush=True)


def _steps(n_sliders: int, requested: int | None) -> int:
    return requested or max(2, min(20, int(2e5 // n_sliders) + 2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=None, help="control steps per timed rollout")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--grid", default=None, help="comma-separated ENVSxAGENTS, e.g. 256x4,4096x4")
    ap.add_argument("--scaling", action="store_true", help="also the agents-per-table scaling table")
    ap.add_argument("--no-vmas", action="store_true")
    ap.add_argument("--pieces", type=int, default=None, help="pieces (threads) the world and the kernels fly in (default: usable CPUs, at most 4)")
    args = ap.parse_args()
    grid = GRID if args.grid is None else tuple(tuple(int(v) for v in g.split("x")) for g in args.grid.split(","))
    have_vmas = not args.no_vmas and importlib.util.find_spec("vmas") is not None
    pieces = default_pieces() if args.pieces is None else args.pieces
    print(f"# {machine()}; float32; best of {args.repeats}, alternated")
    print("# as/s = agent-substeps per second (10 ms each); a = RK4 with cos/sin per stage; b = carried rotation (ceiling),")
    print("# flat (n,) arrays (the headline) and shaped as the world's (envs, agents) arrays (b EA)")
    print("# world: the faster of the jitted rollout flown by formation.world.in_pieces, the batch in k equal pieces at once from")
    print(f"# k threads (k = the largest divisor of envs up to {pieces}), and the same rollout called whole ('one program'; k = 1")
    print("# when it ran faster), as for the kernels a, b: both are what a user of the batched world can call.")
    head = "| envs x agents | k | world as/s | one program as/s | kernel a as/s | ceiling b as/s | b EA as/s | world / a | world / b EA | **world / ceiling** |"
    sep = "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    if have_vmas:
        import torch

        print(f"# VMAS: torch {torch.__version__}, {torch.get_num_threads()} intra-op threads by default; the fastest of one env and k envs")
        print("# of envs/k stepped at once from k threads, each with torch's default threads and with 1 ('k/tT' says which ran);")
        print(f"# '-' above {VMAS_MAX_AGENTS} agents per table (VMAS navigation's reset does not place 32)")
        head += " VMAS agent-steps/s | VMAS k/threads | world / VMAS |"
        sep += "---:|---:|---:|"
    print(head)
    print(sep, flush=True)
    for e, a in grid:
        steps = _steps(e * a, args.steps)
        # The world and the kernels timed in one alternation (each call once
        # per repeat): the ratios compare the same stretches of the machine.
        calls = world_calls(e, a, steps, pieces=pieces)
        for kernel, shape in ((kernel_a, None), (kernel_b, None), (kernel_b, (e, a))):
            calls += kernel_calls(kernel, e * a, steps, shape, pieces)
        n = e * a * steps * SUBSTEPS
        t = best_times_of(calls, args.repeats)
        w_pieces, w_one = n / t[0], n / t[1]
        ka, kb, kb_ea = (n / min(t[i], t[i + 1]) for i in (2, 4, 6))
        w, k = (w_pieces, split_count(e, pieces)) if w_pieces > w_one else (w_one, 1)
        row = (f"| {e} x {a} | {k} | {w:.3g} | {w_one:.3g} | {ka:.3g} | {kb:.3g} | {kb_ea:.3g} "
               f"| {w / ka:.2f} | {w / kb_ea:.3f} | **{w / kb:.3f}** |")
        if have_vmas and a <= VMAS_MAX_AGENTS:
            v, v_way = vmas_rate(e, a, 20, args.repeats, pieces=pieces)
            row += f" {v:.3g} | {v_way} | {w / v:.1f}x |"
        elif have_vmas:
            row += " - | - | - |"
        print(row, flush=True)
    if args.scaling:
        scaling_table(args.steps or 4, args.repeats)


if __name__ == "__main__":
    main()
