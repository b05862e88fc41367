"""The functional, batched environment: ``reset(key)`` and ``step(key, state,
actions)`` over one scenario (``docs/env.md``).

Promises:

* :class:`FormationEnv` holds only static configuration (the frozen
  :class:`~formation.scenario.Scenario` and an :class:`EnvConfig`); it is
  hashable, and every array lives in :class:`EnvState`. ``reset`` and
  ``step`` are pure, jittable and ``vmap``-able over environments (``jax.vmap``
  the bound methods over keys, states and actions).
* Arrays carry a leading agent axis ``A`` (in the scenario's agent order):
  observations ``(A, D)``, actions ``(A, 3)`` / ``(A, N)`` / ``(A,)`` by
  action mode, rewards, terminations and truncations ``(A,)``.
* Each reset samples a fresh dispersed run (``formation.scenario.sample``), so
  the world's parameters travel in the state.
* Terminations are sticky: once an agent terminates (grounded, lost off a
  drop edge, or the timeline finished: every phase succeeded, or one failed)
  it stays terminated, commands nothing and is rewarded 0. Truncation
  (``max_steps`` reached) is reported only for agents not terminated; a
  phase that times out exactly at the last step counts as truncation. An
  episode is over when every agent is terminated or truncated (``state.done``
  all True); :class:`~formation.env.autoreset.AutoReset` restarts it from a start drawn ahead.
* A step is :func:`formation.pipeline.advance` then
  :func:`formation.pipeline.perceive`, the functions the rollout flies.
* The same key and actions give the same trajectory.
* ``reset`` and ``step`` take optional gymnax-style ``params``
  (:class:`~formation.env.params.EnvParams`: reward weights, dispersion and
  noise scales, all arrays), so a sweep over them does not recompile;
  ``None`` is :meth:`FormationEnv.default_params` (the static configuration).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from formation import pipeline, world
from formation.cache import enable_compilation_cache
from formation.controllers import observe
from formation.env import actions as act_mod
from formation.env import bounds
from formation.env import reward as reward_mod
from formation.env.config import EnvConfig
from formation.env.params import EnvParams, default_params, sample_run
from formation.pytree import pytree_dataclass
from formation.scenario import Scenario, load, sample
from formation.scenario.schema import N_THRUSTERS
from formation.shapes import Actions, AgentFlags, Key, Magnitudes, Observations, PerAgent
from formation.tasks import timeline
from formation.tasks.base import Failure


@pytree_dataclass
class EnvState:
    """Everything that changes in one environment.

    Attributes:
        world_params: this episode's sampled (dispersed) world.
        world: the world's state.
        timeline: the phases' state (:mod:`formation.tasks.timeline`, shared with the rollout).
        done: ``(A,)`` bool, the agent has terminated or been truncated.
        terminated: ``(A,)`` bool, the agent has terminated.
        step: int32 control steps of this episode.
        ref_position_m: ``(A, 2)`` the reference position each agent was last
            shown (for the progress shaping).
        valve_fraction: ``(A, N)`` fraction of the last step each valve was open.
        episode_return: ``(A,)`` sum of rewards this episode.
        next_start: ``None``, or under :class:`~formation.env.autoreset.AutoReset` the ``(obs, EnvState)``
            the next episode starts from (sampled ahead).
    """

    world_params: world.WorldParams
    world: world.WorldState
    timeline: timeline.TimelineState
    done: jnp.ndarray
    terminated: jnp.ndarray
    step: jnp.ndarray
    ref_position_m: jnp.ndarray
    valve_fraction: jnp.ndarray
    episode_return: jnp.ndarray
    next_start: Any = None


def _computed_once(raw, ws):
    """``raw`` (the world's :class:`~formation.world.sensing.Observation`)
    with every float reading divided by a 1 that XLA cannot fold
    (``ws.step >= 0``): the same values bit for bit (``x / 1 == x`` in IEEE
    arithmetic), computed once.

    Each reading ends in a cheap elementwise chain (the noise of
    ``jax.random.normal``: an inverse-error-function polynomial, about 77
    operations), and XLA:CPU copies such chains into every fusion that reads
    them: ``rendezvous_v1``'s own-pose noise was computed in 21 fusions of the
    observation's columns. XLA does not copy a divide (an expensive op), so
    each chain now ends in one fusion that writes the reading's buffer: the
    step's optimized program 17,537 -> 15,297 instructions
    (``docs/performance.md``, "A cold compile")."""
    one = (ws.step >= 0).astype(raw.pose.dtype)
    return jax.tree.map(lambda x: x / one if jnp.issubdtype(x.dtype, jnp.floating) else x, raw)


def load_scenario(scenario):
    """A :class:`~formation.scenario.Scenario` from itself, a bundled name or a path."""
    if isinstance(scenario, Scenario):
        return scenario
    return load(scenario)


@dataclasses.dataclass(frozen=True)
class FormationEnv:
    """A scenario as a functional multi-agent environment.

    Attributes:
        scenario: the validated scenario (static).
        config: action mode, episode length, reward weights (static).
    """

    scenario: Any
    config: EnvConfig = EnvConfig()

    def __post_init__(self) -> None:
        enable_compilation_cache()  # compiled steps persist across processes (formation.cache)
        object.__setattr__(self, "scenario", load_scenario(self.scenario))
        if self.config.action_mode == "motion" and self.n_thrusters < 8:
            raise ValueError("the motion action mode needs the paper's eight thrusters")

    def __hash__(self) -> int:  # cached: the scenario is a deep tree
        h = self.__dict__.get("_hash")
        if h is None:
            h = hash((self.scenario, self.config))
            object.__setattr__(self, "_hash", h)
        return h

    # --- static facts -------------------------------------------------------
    @property
    def n_agents(self) -> int:
        return self.scenario.n_agents

    @property
    def agent_names(self) -> tuple[str, ...]:
        return self.scenario.agent_names

    @property
    def n_thrusters(self) -> int:
        return N_THRUSTERS

    @property
    def n_slots(self) -> int:
        s = self.scenario.sensing.slots
        return max(self.n_agents - 1, 1) if s is None else s

    @property
    def obs_size(self) -> int:
        return observe.obs_size(self.n_slots)

    @property
    def action_shape(self) -> tuple[int, ...]:
        return act_mod.action_shape(self.config.action_mode, self.n_thrusters)

    @property
    def max_steps(self) -> int:
        return self.config.max_steps or self.scenario.n_steps

    @property
    def dtype(self):
        return jnp.dtype(self.config.dtype)

    @property
    def duration_s(self) -> float:
        return self.max_steps * self.scenario.control_dt_s

    @property
    def observation_bounds(self):
        """``(low, high)`` float32 ``(D,)``: every observation lies within them
        (clipped; :mod:`formation.env.bounds`)."""
        return bounds.observation_bounds(self.scenario, self.n_slots)

    @property
    def state_size(self) -> int:
        return bounds.state_size(self.n_agents)

    @property
    def state_bounds(self):
        """``(low, high)`` float32 of :meth:`state_vector`."""
        return bounds.state_bounds(self.n_agents)

    def state_vector(self, state: EnvState) -> jnp.ndarray:
        """The global state ``(S,)`` for a centralized critic (ground truth, table
        frame; :func:`formation.env.bounds.state_vector`, ``docs/env.md``)."""
        return bounds.state_vector(state, self.max_steps, len(self.scenario.phases), self.dtype)

    # --- the functional API ---------------------------------------------------
    def default_params(self, **changes) -> EnvParams:
        """The :class:`~formation.env.params.EnvParams` that fly as the static
        configuration says, with ``changes`` by field name (reward weights by
        name too): ``env.default_params(air_cost_per_g=0.2, sensing_noise=2.0)``."""
        return default_params(self.config, **changes)

    def _params(self, params) -> EnvParams:
        return self.default_params() if params is None else params

    def _sample(self, key, params=None):
        if params is None:  # exactly the scenario's own draw
            wp, ws, _run = sample(self.scenario, key, dtype=self.dtype)
            return wp, ws
        return sample_run(self.scenario, key, params, dtype=self.dtype)

    def _observe(self, wp, ws, tl, done, *, key, groups: int = 1, once: bool = False):
        raw, ctx = pipeline.perceive(self.scenario, wp, ws, tl, key=key)
        if once:
            raw = _computed_once(raw, ws)
        if groups == 1:
            obs = observe.flatten(raw, ctx, wp.table.size_m, self.duration_s, done)
            return bounds.clip_observation(obs, self.scenario, self.n_slots), ctx
        # The agents' rows in `groups` blocks, each flattened and clipped on
        # its own (the same elementwise values): no (A, D) buffer.
        a = self.n_agents
        per = -(-a // groups)  # agents per block
        rows = []
        for lo in range(0, a, per):
            hi = min(a, lo + per)
            cut = lambda x: x[lo:hi] if jnp.ndim(x) >= 1 and jnp.shape(x)[0] == a else x  # noqa: E731
            obs = observe.flatten(jax.tree.map(cut, raw), jax.tree.map(cut, ctx), wp.table.size_m, self.duration_s, done[lo:hi])
            rows.append(bounds.clip_observation(obs, self.scenario, self.n_slots))
        return tuple(rows), ctx

    def reset(self, key: Key, params: EnvParams | None = None) -> tuple[Observations, EnvState]:
        """Start an episode.

        Args:
            key: PRNG key (the run's dispersion and the first observation's noise).
            params: optional :class:`~formation.env.params.EnvParams` (the
                dispersion and noise scales act here, on the run's draw).

        Returns:
            ``(obs (A, D), state)``.
        """
        k_run, k_obs = jax.random.split(key)
        wp, ws = self._sample(k_run, params)
        a, n = self.n_agents, self.n_thrusters
        tl = timeline.init(self.scenario, wp, ws)
        done = jnp.zeros((a,), bool)
        obs, ctx = self._observe(wp, ws, tl, done, key=k_obs)
        state = EnvState(
            world_params=wp,
            world=ws,
            timeline=tl,
            done=done,
            terminated=done,
            step=jnp.asarray(0, jnp.int32),
            ref_position_m=jnp.asarray(ctx.ref_pose[:, :2], self.dtype),
            valve_fraction=jnp.zeros((a, n), self.dtype),
            episode_return=jnp.zeros((a,), self.dtype),
        )
        return obs, state

    def step(
        self, key: Key, state: EnvState, actions: Actions, params: EnvParams | None = None
    ) -> tuple[Observations, EnvState, PerAgent, AgentFlags, AgentFlags, dict]:
        """Advance one control step.

        Args:
            key: PRNG key (thrust noise and observation noise).
            state: the environment's state.
            actions: ``(A,) + action_shape`` (see ``docs/env.md``).
            params: optional :class:`~formation.env.params.EnvParams` (the
                reward weights act here).

        Returns:
            ``(obs (A, D), state, rewards (A,), terminations (A,), truncations (A,), info)``
            where ``info`` is a dict of arrays
            (:func:`formation.env.reward.step_info` and the step's costs) and
            ``info["invalid_action"]`` ``(A,)`` flags agents whose action was
            invalid (non-finite, motion index outside ``0..6``) and so fired nothing.

        Raises:
            ValueError: (at trace time) ``actions`` of the wrong shape.
        """
        magnitude_n, saturated = self.command(state, actions)
        invalid = act_mod.invalid_actions(self.config.action_mode, actions) & ~state.done
        obs, new_state, rew, term, trunc, info = self.step_command(key, state, magnitude_n, saturated, params)
        return obs, new_state, rew, term, trunc, dict(info, invalid_action=invalid)

    def command(self, state: EnvState, actions: Actions) -> tuple[Magnitudes, AgentFlags]:
        """The thruster magnitudes ``(A, N)`` (N) and ``saturated`` ``(A,)`` of
        the agents' actions in this env's action mode (nothing for agents
        already done). The first half of :meth:`step`."""
        return act_mod.magnitudes(self.config.action_mode, state.world_params, actions, state.done)

    def step_command(
        self,
        key: Key,
        state: EnvState,
        magnitude_n: Magnitudes,
        saturated: AgentFlags,
        params: EnvParams | None = None,
        obs_groups: int = 1,
        readings_once: bool = False,
    ) -> tuple[Observations, EnvState, PerAgent, AgentFlags, AgentFlags, dict]:
        """The second half of :meth:`step`: the world, the timeline, rewards and
        observations from thruster magnitudes. Independent of the action mode
        (the adapter compiles it once per scenario for every mode).

        The step is :func:`formation.pipeline.advance` (the world and the
        phase machine, as in the rollout) and :func:`formation.pipeline.perceive`
        for the next observation. ``obs_groups > 1`` (the PettingZoo adapter,
        ``formation.env.kernels.obs_groups``): the observations come as a
        tuple of that many ``(rows, D)`` blocks of agents, in order, each
        flattened and clipped apart (the same values bit for bit; no ``(A, D)``
        buffer, so XLA:CPU can run the adapter's step on one thread).
        ``readings_once`` (the adapter): the noisy readings are computed once
        and read by every observation element (:func:`_computed_once`: the
        same values, a smaller program)."""
        w = self._params(params).reward
        wp, ws0 = state.world_params, state.world
        k_world, k_obs = jax.random.split(key)
        ws, tl, events, verdict = pipeline.advance(self.scenario, wp, ws0, state.timeline, magnitude_n, kind="magnitude", key=k_world)

        failed_agent = events.grounded | events.lost
        steps = state.step + 1
        out_of_time = steps >= self.max_steps
        # A phase that times out at the episode's last step ran out of episode:
        # that is a time limit (truncation), not a verdict on the agents.
        time_limit = verdict.failed & (verdict.failure == int(Failure.TIMEOUT)) & out_of_time
        terminated = state.terminated | failed_agent | (verdict.finished & ~time_limit)
        truncated = out_of_time & ~terminated
        done = terminated | truncated | state.done
        obs, ctx = self._observe(wp, ws, tl, state.done, key=k_obs, groups=obs_groups, once=readings_once)

        dtype = self.dtype
        reward, cost = reward_mod.step_reward(w, state, ws, verdict, events, len(self.scenario.phases), dtype)
        new_terminated = terminated & ~state.done
        new_truncated = truncated & ~state.done
        new_state = state.replace(
            world=ws,
            timeline=tl,
            done=done,
            terminated=terminated | state.terminated,
            step=steps,
            ref_position_m=jnp.asarray(ctx.ref_pose[:, :2], dtype),
            valve_fraction=jnp.asarray(events.valve_open_fraction, dtype),
            episode_return=state.episode_return + reward,
        )
        info = dict(reward_mod.step_info(new_state, events, verdict, saturated), **cost)
        return obs, new_state, reward, new_terminated, new_truncated, info

    def null_actions(self) -> Actions:
        """Actions that fire nothing, ``(A,) + action_shape``."""
        return act_mod.null_action(self.config.action_mode, self.n_agents, self.n_thrusters, self.dtype)
