"""Brax's auto-reset for the functional env: :class:`AutoReset` wraps a
:class:`~formation.env.functional.FormationEnv` so that ``step`` restarts
finished episodes from a start drawn ahead (split out of
:mod:`formation.env.functional`).

Promises:

* ``AutoReset(env).reset(key)`` is ``env.reset(key)`` (the same first
  episode), with the next episode's start drawn from ``fold_in(key,
  NEXT_START_TAG)``; ``step`` has the env's signature and selects the stored
  start with ``where`` when the episode ends (no reset computed in a step).
* :meth:`AutoReset.resample` draws a new stored start; until then every
  episode after the first starts from the same one.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from formation.env.functional import EnvState, FormationEnv
from formation.env.params import EnvParams
from formation.pytree import where_tree
from formation.shapes import Actions, AgentFlags, Key, Observations, PerAgent


#: ``fold_in`` tag of the key the next episode's start is drawn with (from a reset's key).
NEXT_START_TAG = 1


@dataclasses.dataclass(frozen=True)
class AutoReset:
    """Wrap a :class:`FormationEnv` so that ``step`` restarts finished episodes
    (brax's auto-reset: the start is drawn ahead and selected with ``where``).

    * ``reset(key)`` is the env's ``reset(key)`` (the same first episode), and
      also draws the start of the *next* episode, ``env.reset(fold_in(key,
      NEXT_START_TAG))``, into ``state.next_start``.
    * ``step`` has the env's signature. When the episode ends (``state.done``
      all True after the step) it returns the stored start's observation and
      state instead, and puts the old episode's last observation in
      ``info["final_obs"]`` and its return in ``info["episode_return"]``
      (``info["episode_done"]`` says when). No reset is computed in ``step``:
      the start is selected with ``where`` (under ``vmap`` a computed reset
      would run every step, for every environment).
    * Every episode after the first starts from the stored start until
      :meth:`resample` draws a new one (the per-step keys still differ, so
      the episodes do too). Trainers call it once per iteration
      (:mod:`formation.env.ippo` does), which costs one reset per iteration
      instead of one per step.
    """

    env: FormationEnv

    def __getattr__(self, name):
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    def __hash__(self) -> int:
        return hash(("autoreset", self.env))

    def reset(self, key: Key, params: EnvParams | None = None) -> tuple[Observations, EnvState]:
        obs, state = self.env.reset(key, params)
        return obs, self.resample(jax.random.fold_in(key, NEXT_START_TAG), state, params)

    def resample(self, key: Key, state: EnvState, params: EnvParams | None = None) -> EnvState:
        """``state`` with a new start for the next episode, drawn with ``key``."""
        return state.replace(next_start=self.env.reset(key, params))

    def step(
        self, key: Key, state: EnvState, actions: Actions, params: EnvParams | None = None
    ) -> tuple[Observations, EnvState, PerAgent, AgentFlags, AgentFlags, dict]:
        k_step, _ = jax.random.split(key)  # the second half was the old per-step reset's key
        return self.step_keyed(k_step, state, actions, params)

    def step_keyed(
        self, k_step: Key, state: EnvState, actions: Actions, params: EnvParams | None = None
    ) -> tuple[Observations, EnvState, PerAgent, AgentFlags, AgentFlags, dict]:
        """:meth:`step` with the env step's own key given (``step`` derives it
        from its key): the rollout's teacher mode flies its own key schedule."""
        obs, new_state, reward, term, trunc, info = self.env.step(k_step, state, actions, params)
        over = jnp.all(new_state.done)
        obs0, state0 = state.next_start
        out_obs = jnp.where(over, obs0, obs)
        out_state = where_tree(over, state0.replace(next_start=state.next_start), new_state)
        info = dict(info, final_obs=obs, episode_done=over, episode_return=new_state.episode_return)
        return out_obs, out_state, reward, term, trunc, info
