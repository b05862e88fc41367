"""The PettingZoo ``ParallelEnv`` adapter over one functional environment.

Promises:

* ``formation.parallel_env(scenario=..., **options)`` builds it; agent names
  are the scenario's. Observation and action spaces are built once and the
  same objects are returned on every call.
* Dicts of NumPy at the boundary; inside, one jitted call per step
  (:func:`kernels`: compiled once per scenario and shared by all action
  modes and adapters; the state stays on the device, packed). Missing
  actions (and those of finished agents) mean "fire nothing"; an action for
  an unknown agent, of the wrong shape, non-finite, or a motion index
  outside ``0..6`` raises ``ValueError`` naming the agent and the space.
* ``observation_space`` is a finite ``Box`` (:mod:`formation.env.bounds`) that
  every observation lies in; ``state()`` is the global state
  (``FormationEnv.state_vector``) in ``state_space``.
* ``metadata["name"]`` is the scenario's versioned name.
* Gymnax-style :class:`~formation.env.params.EnvParams` (reward weights,
  dispersion and noise scales) are traced arguments of the kernels: given
  at construction (``params=``) or to ``reset(options={"params": ...})``
  (from that episode on), any values run through the one compiled kernel.
  Without them the env flies its static configuration, as before.
* Agents that terminate (grounded, lost off a drop edge, timeline finished)
  or are truncated (the scenario's duration, ``max_cycles``) get their last
  observation, reward and flag, and leave ``agents`` on that step.
* ``reset(seed=s)`` restarts the key stream from ``s`` (and seeds the action
  spaces); ``reset()`` continues it. The same seed and actions give the same
  trajectory, equal to the functional env's driven by the keys that
  :func:`kernels` describes.
* ``render_mode="rgb_array"``: ``render()`` returns an ``(H, W, 3)`` uint8
  image; ``"human"``: each ``render()`` logs the last step to rerun
  (``formation.viz.LiveLogger``; a spawned viewer, or ``render_path=`` an .rrd).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from formation.env import actions as act_mod
from formation.env import render as render_mod
from formation.env.actions import N_MOTIONS
from formation.env.config import make_config
from formation.env.functional import FormationEnv
from formation.env.live import log_live
from formation.env.packing import Packer
from formation.env.params import EnvParams
from formation.thrusters import motion_masks

RENDER_MODES = ("rgb_array", "human")


#: Scalar entries of ``info`` the adapter passes on to every agent's info dict.
COMMON_INFO = ("phase", "phase_succeeded", "phase_failed", "success", "failure")
#: Per-agent entries of ``info`` each agent's info dict carries (this step's
#: air drawn, contact and bumper impulses: what the trainers log).
AGENT_INFO = ("air_used_kg", "contacts", "edge_hits")


@functools.lru_cache(maxsize=32)
def kernels(core: FormationEnv):
    """Jitted, packed ``reset`` and ``step`` of an env for the adapter, compiled
    once per (scenario, episode length, rewards, dtype) and shared by every
    adapter and action mode (``core`` has its action mode normalized).

    Both take and return the adapter's key ``k`` and do ``k, use = split(k)``
    inside, so the adapter's trajectory equals the functional env's driven by
    those ``use`` keys. The state stays on the device as packed buffers
    (:class:`~formation.env.packing.Packer`), and everything the host needs
    comes back as one float32 vector (:func:`unflatten_outputs`).

    A step is one device call: the actions come in encoded as the mode-free
    command of :func:`formation.env.actions.encode` (a wrench, duty cycles and
    ``use_wrench``) and :func:`formation.env.actions.thrust_command` maps them
    inside the kernel (``lax.cond``: the allocator runs only in the wrench
    mode), so every action mode shares the one compiled kernel.

    ``reset`` and ``step`` are traced once per configuration per process (XLA's
    persistent cache keeps the compiled code, not the traces:
    ``docs/performance.md``, "Compile time"). The packed layout is read off
    the state ``reset`` traces, so building and resetting traces ``core.reset``
    once, not a second time for its shapes.

    Both take the env's :class:`~formation.env.params.EnvParams` (traced:
    any values, one compile; the adapter passes its own, ``params=``).

    Returns:
        ``(reset(key, params) -> (key, buffers, obs), step(key, buffers, wrench,
        duty, use_wrench, params) -> (key, buffers, flat), unpack(buffers) -> EnvState)``.
    """
    layout: list[Packer] = []

    def packer(state=None) -> Packer:
        # The layout of the state reset returns: taken from reset's own trace
        # (tracers carry the shapes and dtypes); traced for alone only if step
        # or unpack is traced first.
        if not layout:
            if state is None:
                state = jax.eval_shape(core.reset, jax.random.PRNGKey(0))[1]
            layout.append(Packer(state))
        return layout[0]

    def reset(key, params):
        key, use = jax.random.split(key)
        obs, state = core.reset(use, params)
        return key, packer(state).pack(state), obs

    def step(key, buffers, wrench, duty, use_wrench, params):
        key, use = jax.random.split(key)
        state = packer().unpack(buffers)
        mag, sat = act_mod.thrust_command(state.world_params, wrench, duty, use_wrench, state.done)
        obs, state, rew, term, trunc, info = core.step_command(use, state, mag, sat, params)
        f32 = lambda x: jnp.ravel(jnp.asarray(x, jnp.float32))  # noqa: E731
        parts = [obs, rew, term, trunc] + [info[k] for k in AGENT_INFO] + [info[k] for k in COMMON_INFO]
        return key, packer().pack(state), jnp.concatenate([f32(p) for p in parts])

    reset_fn = jax.jit(reset)
    step_fn = jax.jit(step)
    unpack = jax.jit(lambda buffers: packer().unpack(buffers))
    return reset_fn, step_fn, unpack


@functools.lru_cache(maxsize=32)
def state_kernel(core: FormationEnv):
    """Jitted ``buffers -> state vector`` of :func:`kernels`' packed state
    (compiled on the first ``state()`` call only)."""
    _, example = jax.eval_shape(core.reset, jax.random.PRNGKey(0))
    packer = Packer(example)
    return jax.jit(lambda buffers: core.state_vector(packer.unpack(buffers)))


def unflatten_outputs(flat: np.ndarray, n_agents: int, obs_size: int):
    """Split the adapter kernel's float32 vector: ``(obs (A, D), rewards,
    terminations, truncations, per-agent info dict of AGENT_INFO arrays, common info dict)``."""
    a, d = n_agents, obs_size
    i = a * d
    obs = flat[:i].reshape(a, d)
    n = 3 + len(AGENT_INFO)
    rew, term, trunc, *per_agent = (flat[i + k * a : i + (k + 1) * a] for k in range(n))
    rest = flat[i + n * a :]
    common = {k: (bool(v) if k in ("phase_succeeded", "phase_failed", "success") else int(v)) for k, v in zip(COMMON_INFO, rest)}
    return obs, rew, term > 0.5, trunc > 0.5, dict(zip(AGENT_INFO, per_agent)), common


class FormationParallelEnv(ParallelEnv):
    """PettingZoo parallel API over :class:`~formation.env.FormationEnv`.

    Args:
        scenario: a bundled scenario name, a TOML path or a ``Scenario``.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        max_cycles: optional truncation after this many steps (on top of the
            scenario's duration). ``parallel_api_test`` sets this attribute.
        render_width_px: width of ``rgb_array`` images.
        render_path: in ``human`` mode, write the rerun stream to this .rrd
            instead of spawning a viewer.
        params: traced env parameters (no recompile): an
            :class:`~formation.env.params.EnvParams`, or a dict of changes to
            the defaults by field name (``{"air_cost_per_g": 1.0,
            "initial_dispersion": 0.5}``, :meth:`FormationEnv.default_params`).
            ``reset(options={"params": ...})`` replaces them.
        **options: :func:`formation.env.config.make_config` options
            (``action_mode``, ``max_steps``, reward weights, ``dtype``).
    """

    #: ``name`` is replaced per instance by the scenario's versioned name.
    metadata = {"name": "formation", "render_modes": list(RENDER_MODES), "render_fps": 2, "is_parallelizable": True}

    def __init__(
        self,
        scenario="docking_v1",
        render_mode: str | None = None,
        max_cycles: int | None = None,
        render_width_px: int = 400,
        render_path: str | None = None,
        params=None,
        **options,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}")
        self._init_args = dict(
            scenario=scenario,
            render_mode=render_mode,
            max_cycles=max_cycles,
            render_width_px=render_width_px,
            render_path=render_path,
            params=params,
            **options,
        )
        self.fenv = FormationEnv(scenario, make_config(**options))
        self.scenario = self.fenv.scenario
        self.render_mode = render_mode
        self.max_cycles = max_cycles
        self.render_width_px = render_width_px
        self.render_path = render_path
        self.possible_agents = list(self.fenv.agent_names)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.metadata = {**type(self).metadata, "name": self.scenario.name}
        low, high = self.fenv.observation_bounds
        self._obs_spaces = {a: spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents}
        self._act_spaces = {a: self._make_action_space() for a in self.possible_agents}
        s_low, s_high = self.fenv.state_bounds
        self.state_space = spaces.Box(s_low, s_high, dtype=np.float32)
        core = dataclasses.replace(self.fenv, config=dataclasses.replace(self.fenv.config, action_mode="duty"))
        self._core = core
        self._reset_fn, self._step_fn, self._unpack = kernels(core)
        self.params = self._check_params(params)
        a, n = len(self.possible_agents), self.fenv.n_thrusters
        self._mode = self.fenv.config.action_mode
        self._motion_duty = motion_masks(n).astype(np.float32)
        self._use_wrench = np.asarray(self._mode == "wrench")
        self._zero_wrench = np.zeros((a, 3), np.float32)
        self._zero_duty = np.zeros((a, n), np.float32)
        self._key = jax.random.PRNGKey(0)
        self._state = None
        self._cycles = 0
        self._logger = None
        self._host_prev = None
        self._host = None

    # Pickling (SuperSuit copies envs with cloudpickle): rebuild from the
    # constructor's arguments, so the compiled kernels are shared, not copied.
    def __getstate__(self):
        return {"init_args": self._init_args, "max_cycles": self.max_cycles, "params": jax.device_get(self.params)}

    def __setstate__(self, state):
        self.__init__(**state["init_args"])
        self.max_cycles = state["max_cycles"]
        self.params = self._check_params(state["params"])

    # --- parameters -----------------------------------------------------------
    def _check_params(self, params) -> EnvParams:
        """``params`` (``None``, a dict of changes or an ``EnvParams``) as the
        kernels' ``EnvParams``: the default's structure, its dtype, every leaf
        a scalar (so a new value never changes the traced signature)."""
        base = self._core.default_params()
        if params is None:
            return base
        if isinstance(params, dict):
            return self._core.default_params(**params)
        if not isinstance(params, EnvParams):
            raise TypeError(f"params must be None, a dict of changes or an EnvParams, got {type(params).__name__}")
        dtype = self.fenv.dtype
        for path, leaf in jax.tree_util.tree_leaves_with_path(params):
            if np.shape(leaf) != ():
                raise ValueError(f"params{jax.tree_util.keystr(path)} must be a scalar (one environment), got shape {np.shape(leaf)}")
        return jax.tree.map(lambda x: jnp.asarray(x, dtype), params)

    # --- spaces ---------------------------------------------------------------
    def _make_action_space(self):
        mode = self.fenv.config.action_mode
        if mode == "wrench":
            return spaces.Box(-1.0, 1.0, (3,), np.float32)
        if mode == "duty":
            return spaces.Box(0.0, 1.0, (self.fenv.n_thrusters,), np.float32)
        return spaces.Discrete(N_MOTIONS)

    def observation_space(self, agent):
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_spaces[agent]

    def state(self) -> np.ndarray:
        """The global state (``FormationEnv.state_vector``: ground truth, table
        frame, ``docs/env.md``), a float32 array in ``state_space``."""
        if self._state is None:
            raise RuntimeError("call reset() before state()")
        return np.asarray(state_kernel(self._core)(self._state), np.float32)

    @property
    def num_agents(self) -> int:
        return len(self.agents)

    @property
    def max_num_agents(self) -> int:
        return len(self.possible_agents)

    # --- episode --------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; returns ``(observations, infos)``.

        ``options={"params": p}`` sets the env parameters (as ``params=`` of
        the constructor) for this episode and the next ones. Other keys are
        ignored (PettingZoo's own ``parallel_api_test`` passes
        ``{"options": 1}``)."""
        if options and "params" in options:
            self.params = self._check_params(options["params"])
        if seed is not None:
            self._key = jax.random.PRNGKey(seed)
            for i, a in enumerate(self.possible_agents):
                self._act_spaces[a].seed(seed + i)
        self._key, self._state, obs = self._reset_fn(self._key, self.params)
        self.agents = list(self.possible_agents)
        self._cycles = 0
        self._host_prev = self._host = None
        obs = np.asarray(obs)
        if self.render_mode == "human":
            self.render()
        return {a: obs[i] for i, a in enumerate(self.agents)}, {a: {} for a in self.agents}

    def step(self, actions: dict):
        """One control step for the live agents; returns the five PettingZoo dicts."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        wrench, duty = self._zero_wrench, self._zero_duty
        live = self.agents
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"actions for unknown agent(s) {unknown!r}; this env's agents are {self.possible_agents}")
        # Finished agents' actions are ignored (PettingZoo: they have left `agents`).
        given = [
            (self._index[a], act_mod.check_host_action(a, self._mode, act, self._act_spaces[a])) for a, act in actions.items() if a in live
        ]
        if self._mode == "wrench":
            wrench = wrench.copy()
            for i, act in given:
                wrench[i] = act
        elif self._mode == "duty":
            duty = duty.copy()
            for i, act in given:
                duty[i] = act
        else:
            duty = duty.copy()
            for i, act in given:
                duty[i] = self._motion_duty[int(act)]
        prev = self.host() if self.render_mode == "human" else None
        self._key, self._state, flat = self._step_fn(self._key, self._state, wrench, duty, self._use_wrench, self.params)
        self._cycles += 1
        obs, rew, term, trunc, per_agent, common = unflatten_outputs(np.array(flat), len(self.possible_agents), self.fenv.obs_size)
        if self.max_cycles is not None and self._cycles >= self.max_cycles:
            trunc = trunc | ~term
        self._host_prev, self._host = prev, None
        o, r, te, tr, inf = {}, {}, {}, {}, {}
        for a in live:
            i = self._index[a]
            o[a] = obs[i]
            r[a] = float(rew[i])
            te[a] = bool(term[i])
            tr[a] = bool(trunc[i]) and not te[a]
            inf[a] = {**common, **{k: float(v[i]) for k, v in per_agent.items()}}
        self.agents = [a for a in live if not (te[a] or tr[a])]
        if self.render_mode == "human":
            self.render()
        return o, r, te, tr, inf

    # --- rendering ------------------------------------------------------------
    @property
    def env_state(self):
        """The current :class:`~formation.env.EnvState` (unpacked; for inspection)."""
        return None if self._state is None else self._unpack(self._state)

    def host(self) -> dict:
        """NumPy copies of what rendering needs from the current state (cached per step)."""
        if self._host is None:
            self._host = self._pull_host()
        return self._host

    def _pull_host(self) -> dict:
        s = self.env_state
        wp = s.world_params
        host = jax.device_get(
            {
                "time_s": s.world.time_s,
                "state6": s.world.sliders.state,
                "grounded": s.world.sliders.grounded,
                "lost": s.world.lost,
                "ref": s.ref_position_m,
                "valve": s.valve_fraction,
                "phase": s.timeline.phase,
                "radius": wp.slider.platform.radius_m,
                "size": wp.table.size_m,
                "tpos": wp.slider.thrusters.position_m,
                "tang": wp.slider.thrusters.nozzle_angle_rad,
            }
        )
        return host

    def render(self):
        """``rgb_array``: the table as an ``(H, W, 3)`` uint8 array; ``human``: log to rerun."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode")
            return None
        if self._state is None:
            raise RuntimeError("call reset() before render()")
        h = self.host()
        if self.render_mode == "rgb_array":
            active = np.ones(len(self.possible_agents), bool)
            ref = np.concatenate([h["ref"], np.zeros((len(active), 1))], axis=-1)
            return render_mod.draw_table(
                h["state6"],
                h["radius"],
                h["size"],
                grounded=h["grounded"],
                lost=h["lost"],
                ref_pose=ref,
                active=active,
                thruster_position_m=h["tpos"],
                nozzle_angle_rad=h["tang"],
                valve_fraction=h["valve"],
                width_px=self.render_width_px,
            )
        self._render_human()
        return None

    def _render_human(self) -> None:
        self._logger = log_live(self, self._logger)

    def close(self) -> None:
        if self._logger is not None:
            self._logger.close()
            self._logger = None


def parallel_env(scenario="docking_v1", **options) -> FormationParallelEnv:
    """``formation.parallel_env(scenario=..., **options)``: see :class:`FormationParallelEnv`."""
    return FormationParallelEnv(scenario=scenario, **options)
