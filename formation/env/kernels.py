"""The PettingZoo adapter's device programs (:mod:`formation.env.parallel`).

Promises:

* :func:`kernels` of a :class:`~formation.env.FormationEnv` (its action mode
  normalized) are the adapter's jitted ``reset``, ``step`` and ``unpack``,
  compiled once per (scenario, episode length, rewards, dtype) and shared
  by every adapter and action mode of that env.
* A step is one device call that moves few arrays: the key, the packed
  state (:class:`~formation.env.packing.Packer`, buffers of at most
  :data:`SEQUENTIAL_BUFFER_BYTES`, donated to the call), one float32 command
  vector (:class:`Command`) and the packed
  :class:`~formation.env.params.EnvParams`; everything the host needs comes
  back as one float32 vector (:func:`unflatten_outputs`), or where that is
  over 512 bytes as pieces that are not (:func:`obs_groups`,
  :func:`host_outputs`): then no buffer of the step's program is over
  XLA:CPU's limit for running it on the calling thread.
* Both programs do ``k, use = split(k)`` on the adapter's key, so the
  adapter's trajectory equals the functional env's driven by those ``use``
  keys.
* :func:`prepare_first_step` (the adapter's first ``reset``) readies both
  programs' jit caches with the step's executable loaded (or compiled) on a
  worker thread while ``reset``'s lowers and loads: the same programs, called
  the same way after it; :func:`wait_step` joins it before the first step.
* :func:`host_key` is ``jax.random.PRNGKey(seed)`` made on the host (the same
  two words), so a seed costs no device program.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import weakref
from concurrent.futures import Future, ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np

from formation.buffered import SEQUENTIAL_BUFFER_BYTES
from formation.cache import collector_paused
from formation.env import actions as act_mod
from formation.env.functional import FormationEnv
from formation.env.packing import Packer
from formation.env.params import host_params
from formation.executables import Program

#: Scalar entries of ``info`` the adapter passes on to every agent's info dict.
COMMON_INFO = ("phase", "phase_succeeded", "phase_failed", "success", "failure")
#: Per-agent entries of ``info`` each agent's info dict carries (this step's
#: air drawn, contact and bumper impulses: what the trainers log).
AGENT_INFO = ("air_used_kg", "contacts", "edge_hits")
#: Entries of :data:`COMMON_INFO` that are flags (the others are integers).
COMMON_FLAGS = ("phase_succeeded", "phase_failed", "success")
#: XLA options of the adapter's programs. XLA:CPU's older (elemental) fusion
#: emitters compile the adapter's step in half the CPU time of the default
#: fusion emitters (rendezvous_v1 12.7 -> 7.8 s, goto_v1 8.4 -> 4.2 s) and
#: run it as fast, with outputs equal bit for bit (``docs/performance.md``,
#: "The PettingZoo step").
COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


@dataclasses.dataclass(frozen=True)
class Command:
    """Layout of the step's float32 command vector for ``A`` agents and ``N``
    thrusters: the mode-free command of :func:`formation.env.actions.encode`
    in one array, ``[wrench (A * 3), duty (A * N), use_wrench]``.

    The host fills it (a wrench row per agent in the wrench mode, a duty row
    in the duty and motion modes) and the kernel reads it back with
    :meth:`split`; ``use_wrench`` is 1.0 or 0.0.
    """

    n_agents: int
    n_thrusters: int

    @property
    def size(self) -> int:
        return self.n_agents * (3 + self.n_thrusters) + 1

    def empty(self, use_wrench: bool) -> np.ndarray:
        """A command that fires nothing (every row zero), in one action mode."""
        cmd = np.zeros(self.size, np.float32)
        cmd[-1] = 1.0 if use_wrench else 0.0
        return cmd

    def rows(self, cmd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Writable ``(A, 3)`` wrench and ``(A, N)`` duty views of a host ``cmd``."""
        a, n = self.n_agents, self.n_thrusters
        return cmd[: a * 3].reshape(a, 3), cmd[a * 3 : a * (3 + n)].reshape(a, n)

    def split(self, cmd):
        """``(wrench (A, 3), duty (A, N), use_wrench)`` of a traced ``cmd``."""
        a, n = self.n_agents, self.n_thrusters
        wrench = cmd[: a * 3].reshape(a, 3)
        duty = cmd[a * 3 : a * (3 + n)].reshape(a, n)
        return wrench, duty, cmd[-1] > 0.5


@functools.lru_cache(maxsize=32)
def kernels(core: FormationEnv):
    """Jitted, packed ``reset`` and ``step`` of an env for the adapter, compiled
    once per (scenario, episode length, rewards, dtype) and shared by every
    adapter and action mode (``core`` has its action mode normalized).

    Both take and return the adapter's key ``k`` and do ``k, use = split(k)``
    inside, so the adapter's trajectory equals the functional env's driven by
    those ``use`` keys. The state stays on the device as packed buffers
    (:class:`~formation.env.packing.Packer`; ``step`` donates them, so the
    state is updated in place), and everything the host needs comes back as
    one float32 vector (:func:`unflatten_outputs`).

    A step is one device call: the actions come in as the :class:`Command`
    vector (the mode-free command of :func:`formation.env.actions.encode`)
    and :func:`formation.env.actions.thrust_command` maps them inside the
    kernel (``lax.cond``: the allocator runs only in the wrench mode), so
    every action mode shares the one compiled kernel. The env's
    :class:`~formation.env.params.EnvParams` (traced: any values, one compile)
    come in packed too (:func:`params_packer`).

    ``reset`` and ``step`` are traced once per configuration per process (XLA's
    persistent cache keeps the compiled code, not the traces:
    ``docs/performance.md``, "Compile time"). The packed layout is read off
    the state ``reset`` traces, so building and resetting traces ``core.reset``
    once, not a second time for its shapes.

    Returns:
        ``(reset(key, params) -> (key, buffers, obs), step(key, buffers, command,
        params_buffers) -> (key, buffers, flat), unpack(buffers) -> EnvState)``.
    """
    layout = _layout(core)
    command = Command(core.n_agents, core.n_thrusters)
    groups = obs_groups(core)
    params_layout = params_packer(core)

    def packer(state=None) -> Packer:
        # The layout of the state reset returns: taken from reset's own trace
        # (tracers carry the shapes and dtypes); traced for alone only if step
        # or unpack is traced first.
        if not layout:
            if state is None:
                state = jax.eval_shape(core.reset, jax.random.PRNGKey(0))[1]
            layout.append(Packer(state, SEQUENTIAL_BUFFER_BYTES))
        return layout[0]

    def reset(key, params):
        key, use = jax.random.split(key)
        obs, state = core.reset(use, params)
        return key, packer(state).pack(state), obs

    def step(key, buffers, cmd, params_buffers):
        key, use = jax.random.split(key)
        state = packer().unpack(buffers)
        wp = state.world_params
        state = state.replace(world_params=wp.replace(substep_chunk=substep_chunk(wp)))
        params = params_layout.unpack(params_buffers)
        wrench, duty, use_wrench = command.split(cmd)
        mag, sat = act_mod.thrust_command(state.world_params, wrench, duty, use_wrench, state.done)
        obs, state, rew, term, trunc, info = core.step_command(use, state, mag, sat, params, obs_groups=groups, readings_once=True)
        f32 = lambda x: jnp.ravel(jnp.asarray(x, jnp.float32))
        parts = [rew, term, trunc] + [info[k] for k in AGENT_INFO] + [info[k] for k in COMMON_INFO]
        if groups == 1:
            return key, packer().pack(state), jnp.concatenate([f32(p) for p in [obs] + parts])
        return key, packer().pack(state), tuple(f32(o) for o in obs) + (jnp.concatenate([f32(p) for p in parts]),)

    # reset and step may come whole from the executable store (formation.executables:
    # keyed by everything they close over, core, without tracing them).
    options = compiler_options()
    jit = functools.partial(jax.jit, compiler_options=options)
    reset_fn = Program("env-reset", jit(reset), core, compiler_options=options)
    step_fn = Program("env-step", jit(step, donate_argnums=(1,)), core, compiler_options=options, donate_argnums=(1,))
    unpack = jit(lambda buffers: packer().unpack(buffers))
    return reset_fn, step_fn, unpack


def host_outputs(flat) -> np.ndarray:
    """The step's output vector on the host, for :func:`unflatten_outputs`:
    its one array, or its pieces (:func:`obs_groups`) joined in order."""
    if isinstance(flat, tuple):
        return np.concatenate([np.asarray(p) for p in flat])
    return np.array(flat)


def substep_chunk(world_params) -> int:
    """The ``WorldParams.substep_chunk`` of the adapter's step: the largest
    block of substeps (all ``S`` of them included) whose ``(chunk, A)`` rows
    fit :data:`SEQUENTIAL_BUFFER_BYTES`; each block then builds its own rows
    of the valve pattern and the drive, so that no buffer of the program holds
    a whole step's ``(S, A, N)`` valves and the substep loop's body runs on the
    calling thread (0: the body's ``(A, A)`` pair arrays do not fit, and the
    world builds the whole pattern once, as in a batched rollout). Same
    trajectory bit for bit (``tests/env``)."""
    s = world_params.slider.timing.substeps_per_control
    row = world_params.n_agents * jnp.dtype(world_params.dtype).itemsize
    limit = SEQUENTIAL_BUFFER_BYTES
    if world_params.n_agents * row > limit:
        return 0
    return max((c for c in range(1, s + 1) if s % c == 0 and c * row <= limit), default=0)


def output_size(core: FormationEnv) -> int:
    """Values in the step's float32 output vector (:func:`unflatten_outputs`)."""
    a = core.n_agents
    return a * core.obs_size + (3 + len(AGENT_INFO)) * a + len(COMMON_INFO)


def obs_groups(core: FormationEnv) -> int:
    """Blocks of agents whose observation rows the step computes and returns
    apart: 1 (one output vector) where the whole output vector fits
    :data:`SEQUENTIAL_BUFFER_BYTES`; else as few blocks as keep each block's
    rows within it, the rest of the outputs one more piece (``rendezvous_v1``:
    two blocks of two agents, 352 bytes each, and 29 values)."""
    if 4 * output_size(core) <= SEQUENTIAL_BUFFER_BYTES:
        return 1
    row = 4 * core.obs_size
    per = max(1, SEQUENTIAL_BUFFER_BYTES // row)
    return -(-core.n_agents // per)


@functools.lru_cache(maxsize=32)
def params_packer(core: FormationEnv) -> Packer:
    """The packed layout of ``core``'s :class:`~formation.env.params.EnvParams`
    (every leaf a scalar: one buffer per dtype), as :func:`kernels`' step takes them
    (read off host defaults: the shapes and dtypes are those of ``core.default_params()``)."""
    return Packer(host_params(core.config, None))


def pack_params(core: FormationEnv, params) -> tuple:
    """``params`` as the device buffers :func:`kernels`' step takes (built once
    per change of the params, not per step)."""
    return jax.device_put(tuple(np.concatenate([np.ravel(np.asarray(x)) for x in g]) for g in params_packer(core).groups(params)))


@functools.lru_cache(maxsize=32)
def _layout(core: FormationEnv) -> list[Packer]:
    """The packed layout of ``core``'s state, shared by :func:`kernels` and
    :func:`state_kernel`: empty until the first trace that needs it fills it
    (``reset``'s own, normally)."""
    return []


@functools.lru_cache(maxsize=32)
def state_kernel(core: FormationEnv):
    """Jitted ``buffers -> state vector`` of :func:`kernels`' packed state
    (compiled on the first ``state()`` call only). The layout is the one
    ``reset``'s trace made, so ``reset`` is not traced again for its shapes."""
    layout = _layout(core)

    def vector(buffers):
        if not layout:  # state() before any reset of this config: trace reset for the shapes
            layout.append(Packer(jax.eval_shape(core.reset, jax.random.PRNGKey(0))[1], SEQUENTIAL_BUFFER_BYTES))
        return core.state_vector(layout[0].unpack(buffers))

    return jax.jit(vector, compiler_options=compiler_options())


#: Seeds below this are made on the host by :func:`host_key` (any other goes to JAX).
HOST_SEED_LIMIT = 2**31


def host_key(seed: int):
    """``jax.random.PRNGKey(seed)`` as a host uint32 array, equal word for word:
    JAX's threefry seeding is ``[seed >> 32, seed & 0xFFFFFFFF]``, which is
    ``[0, seed]`` for ``0 <= seed < 2**31``. No device op (``PRNGKey``'s first
    call compiles two small programs: about 0.1 s of a first start). Other
    seeds, and a PRNG other than the default threefry keys, go to JAX."""
    seed = int(seed)
    if 0 <= seed < HOST_SEED_LIMIT and jax.config.jax_default_prng_impl == "threefry2x32" and not jax.config.jax_enable_custom_prng:
        return np.array([0, seed], np.uint32)
    return jax.random.PRNGKey(seed)


#: The worker thread that loads (or compiles) a step's executable, per process
#: (a forked child gets its own: the parent's thread does not exist there).
_WORKER: tuple[int, ThreadPoolExecutor] | None = None
#: Step programs being readied: ``step_fn -> (pid, Future)``.
_READYING: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _worker() -> ThreadPoolExecutor:
    global _WORKER
    if _WORKER is None or _WORKER[0] != os.getpid():
        _WORKER = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="formation-load"))
    return _WORKER[1]


def prepare_first_step(reset_fn, step_fn, key, params, command, params_buffers) -> Future | None:
    """Ready :func:`kernels`' ``reset`` and ``step`` for their first calls with
    these arguments (``command`` and ``params_buffers`` as the step will get
    them), overlapping what can run at the same time: ``reset`` is traced here
    (its trace gives the packed layout), the step traced and lowered, then the
    step's executable loaded from the persistent cache (or compiled) on a
    worker thread while ``reset``'s program is lowered and loaded here (XLA
    releases the GIL while it loads and compiles). jit's own caches keep the
    results, so the calls that follow neither trace nor lower again
    (``tests/env/test_params.py`` counts the traces). Where the executable
    store (:mod:`formation.executables`) has both programs for these
    arguments, nothing is traced: the step loads on the worker while
    ``reset`` loads here, and the calls go to the loaded executables; a
    start that compiles stores both for the next one.

    Returns the step's future for :func:`wait_step`, or ``None`` when the step
    was readied or called before in this process. Nothing raised here
    propagates: a failing program fails again, with its own error, when it
    is called."""
    if getattr(step_fn, "loaded", None) is not None or getattr(step_fn, "_cache_size", lambda: 0)() or _pending(step_fn) is not None:
        return _pending(step_fn)
    # Python's cyclic collector would run ~240 times while the two programs
    # are traced and lowered (docs/performance.md).
    with collector_paused():
        return _prepare(reset_fn, step_fn, key, params, command, params_buffers)


def _prepare(reset_fn, step_fn, key, params, command, params_buffers) -> Future | None:
    # The store's keys (formation.executables; None where it is off). The
    # step's packed buffers are reset's outputs: their layout is keyed by the
    # env itself, not by an aval read off a trace.
    reset_key = _store_key(reset_fn, (key, params))
    step_key = _store_key(step_fn, (key, command, params_buffers))
    if reset_key is not None and step_key is not None and reset_fn.stored(reset_key) and step_fn.stored(step_key):
        future = _worker().submit(_load_step, reset_fn, step_fn, step_key, key, params, command, params_buffers)
        _READYING[step_fn] = (os.getpid(), future)
        if not reset_fn.load(reset_key):
            try:
                reset_fn.compile(reset_fn.trace(key, params).lower(), reset_key)
            except Exception:  # noqa: BLE001 - as below
                pass
        return future
    try:
        traced = reset_fn.trace(key, params)
        lowered = _lower_step(step_fn, traced.out_info, command, params_buffers)
    except Exception:  # noqa: BLE001 - the real call raises it with its own traceback
        return None
    # The step's persistent-cache entry is written from its second call on
    # (formation.executables: about 0.5 s off the path to the first step).
    future = _worker().submit(_compile, step_fn, lowered, step_key, defer_write=True)
    _READYING[step_fn] = (os.getpid(), future)
    try:
        _compile(reset_fn, traced.lower(), reset_key)
    except Exception:  # noqa: BLE001 - as above
        pass
    return future


def _store_key(fn, args) -> str | None:
    return fn.key(args) if isinstance(fn, Program) else None


def _compile(fn, lowered, key, *, defer_write=False):
    return fn.compile(lowered, key, defer_write=defer_write) if isinstance(fn, Program) else lowered.compile()


def _lower_step(step_fn, reset_out_info, command, params_buffers):
    plain = lambda x: jax.ShapeDtypeStruct(np.shape(x), x.dtype)
    key_s, buffers_s, _ = reset_out_info
    return step_fn.trace(plain(key_s), jax.tree.map(plain, buffers_s), plain(command), jax.tree.map(plain, params_buffers)).lower()


def _load_step(reset_fn, step_fn, step_key, key, params, command, params_buffers) -> None:
    """The worker's part of a stored start: load the step, or (its entry
    unreadable) trace, lower, compile and store it."""
    if step_fn.load(step_key):
        return
    out_info = jax.eval_shape(reset_fn.jitted, key, params)
    _compile(step_fn, _lower_step(step_fn, out_info, command, params_buffers), step_key, defer_write=True)


def _pending(step_fn) -> Future | None:
    entry = _READYING.get(step_fn)
    return entry[1] if entry is not None and entry[0] == os.getpid() else None


def wait_step(future: Future | None) -> None:
    """Wait for :func:`prepare_first_step`'s worker (its errors are left to
    the step's own call)."""
    if future is not None:
        future.exception()


def compiler_options() -> dict | None:
    """:data:`COMPILER_OPTIONS` on the CPU (XLA:CPU options), ``None`` elsewhere."""
    return dict(COMPILER_OPTIONS) if jax.default_backend() == "cpu" else None


def unflatten_outputs(flat: np.ndarray, n_agents: int, obs_size: int):
    """Split the step kernel's float32 vector (on the host): ``(obs (A, D)``
    (a view of ``flat``), ``rewards`` (floats), ``terminations``,
    ``truncations`` (bools), per-agent info dict of AGENT_INFO lists (floats),
    common info dict ``)``; each per-agent list is in the env's agent order."""
    a, d = n_agents, obs_size
    i = a * d
    obs = flat[:i].reshape(a, d)
    tail = flat[i:].tolist()  # Python floats at once: cheaper than one float() per entry
    n = 3 + len(AGENT_INFO)
    rew, term, trunc, *per_agent = (tail[k * a : (k + 1) * a] for k in range(n))
    common = {k: (bool(v) if k in COMMON_FLAGS else int(v)) for k, v in zip(COMMON_INFO, tail[n * a :])}
    return obs, rew, [t > 0.5 for t in term], [t > 0.5 for t in trunc], dict(zip(AGENT_INFO, per_agent)), common
