"""The PettingZoo ``ParallelEnv`` adapter over one functional environment.

Promises:

* ``formation.parallel_env(scenario=..., **options)`` builds it; agent names
  are the scenario's. Observation and action spaces are built once and the
  same objects are returned on every call.
* Dicts of NumPy at the boundary; inside, one jitted call per step
  (:func:`formation.env.kernels.kernels`: compiled once per scenario and
  shared by all action modes and adapters; the state stays on the device,
  packed; the actions go in as one float32 vector, everything the dicts
  need comes back as another). Missing actions (and those of finished
  agents) mean "fire nothing"; an action for an unknown agent, of the wrong
  shape, non-finite, or a motion index outside ``0..6`` raises
  ``ValueError`` naming the agent and the space.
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
  spaces); ``reset()`` continues it. A process's first ``reset`` also readies
  the step's program (:func:`formation.env.kernels.prepare_first_step`: its
  executable loads on a worker thread while reset's does), so the first
  ``step`` starts at once. The same seed and actions give the same
  trajectory, equal to the functional env's driven by the keys that
  :func:`formation.env.kernels.kernels` describes.
* ``render_mode="rgb_array"``: ``render()`` returns an ``(H, W, 3)`` uint8
  image; ``"human"``: each ``render()`` logs the last step to rerun
  (``formation.viz.LiveLogger``; a spawned viewer, or ``render_path=`` an .rrd).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from formation.env import actions as act_mod
from formation.env import render as render_mod
from formation.env.actions import N_MOTIONS
from formation.env.config import make_config
from formation.env.dispatch import prefer_sync_for_envs
from formation.env.functional import FormationEnv
from formation.env.kernels import (
    AGENT_INFO,
    COMMON_INFO,
    Command,
    host_key,
    host_outputs,
    kernels,
    pack_params,
    prepare_first_step,
    state_kernel,
    unflatten_outputs,
    wait_step,
)
from formation.env.live import log_live
from formation.env.params import EnvParams, host_params
from formation.thrusters import motion_masks

__all__ = ["AGENT_INFO", "COMMON_INFO", "FormationParallelEnv", "kernels", "parallel_env", "state_kernel", "unflatten_outputs"]

RENDER_MODES = ("rgb_array", "human")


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
        # Before any JAX work: the step's programs on this thread, not the pool's,
        # where JAX has not started (formation.env.dispatch; FORMATION_CPU_DISPATCH).
        prefer_sync_for_envs()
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
        self.params = params
        a, n = len(self.possible_agents), self.fenv.n_thrusters
        self._mode = self.fenv.config.action_mode
        self._motion_duty = motion_masks(n).astype(np.float32)
        self._command = Command(a, n)
        self._empty_command = self._command.empty(use_wrench=self._mode == "wrench")
        self._obs_size = self.fenv.obs_size
        self._key = host_key(0)
        self._first_step = None  # kernels.prepare_first_step's worker, until the first step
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
        self.params = state["params"]

    # --- parameters -----------------------------------------------------------
    @property
    def params(self) -> EnvParams:
        """The env parameters the kernels fly (set with ``params=``, a
        ``reset(options={"params": ...})`` or by assignment: ``None``, a
        dict of changes or an ``EnvParams``); packed for the step once per change."""
        return self._params

    @params.setter
    def params(self, value) -> None:
        self._params = self._check_params(value)
        self._params_buffers = pack_params(self._core, self._params)

    def _check_params(self, params) -> EnvParams:
        """``params`` (``None``, a dict of changes or an ``EnvParams``) as the
        kernels' ``EnvParams``: the default's structure, its dtype, every leaf
        a scalar (so a new value never changes the traced signature;
        :func:`formation.env.params.host_params`: NumPy scalars, no device op)."""
        return host_params(self._core.config, params)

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
            self.params = options["params"]
        if seed is not None:
            self._key = host_key(seed)
            for i, a in enumerate(self.possible_agents):
                self._act_spaces[a].seed(seed + i)
        # A first start readies the step's program while reset's loads (docs/performance.md).
        self._first_step = prepare_first_step(self._reset_fn, self._step_fn, self._key, self.params, self._empty_command, self._params_buffers)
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
        index, live = self._index, self.agents
        unknown = [a for a in actions if a not in index]
        if unknown:
            raise ValueError(f"actions for unknown agent(s) {unknown!r}; this env's agents are {self.possible_agents}")
        # The command vector (kernels.Command): a wrench row per agent in the
        # wrench mode, a duty row otherwise (a motion's row of motion_masks);
        # zero rows fire nothing. Finished agents' actions are ignored
        # (PettingZoo: they have left `agents`).
        command = self._empty_command.copy()
        wrench, duty = self._command.rows(command)
        mode, spaces_, motion = self._mode, self._act_spaces, self._mode == "motion"
        rows = wrench if mode == "wrench" else duty
        playing = set(live)
        for a, act in actions.items():
            if a in playing:
                x = act_mod.check_host_action(a, mode, act, spaces_[a], finite=motion)
                rows[index[a]] = self._motion_duty[x] if motion else x
        if not motion and not np.isfinite(rows).all():
            # One test for every row; the first offending agent raises, with
            # the message check_host_action gives alone (a finite float64 action
            # beyond float32's range is not an error: it clips, as before).
            for a, act in actions.items():
                if a in playing and not np.isfinite(rows[index[a]]).all():
                    act_mod.check_host_action(a, mode, act, spaces_[a])
        prev = self.host() if self.render_mode == "human" else None
        if self._first_step is not None:
            wait_step(self._first_step)
            self._first_step = None
        self._key, self._state, flat = self._step_fn(self._key, self._state, command, self._params_buffers)
        self._cycles += 1
        obs, rew, term, trunc, per_agent, common = unflatten_outputs(host_outputs(flat), len(self.possible_agents), self._obs_size)
        if self.max_cycles is not None and self._cycles >= self.max_cycles:
            trunc = [True] * len(trunc)  # and not terminated, below
        self._host_prev, self._host = prev, None
        o, r, te, tr, inf = {}, {}, {}, {}, {}
        for a in live:
            i = index[a]
            o[a] = obs[i]
            r[a] = rew[i]
            te[a] = term[i]
            tr[a] = trunc[i] and not term[i]
            inf[a] = {**common, **{k: v[i] for k, v in per_agent.items()}}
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
