"""A batched Stable-Baselines3 ``VecEnv`` over the functional env: parameter
sharing over agents x environments, one jitted call per step (``docs/env.md``,
"Wrappers").

Needs the optional ``stable-baselines3`` package (the ``rl`` extra).

Promises:

* :class:`FormationVecEnv` runs ``n_envs`` environments of a scenario with
  ``A`` agents each as ``num_envs = n_envs * A`` SB3 sub-environments, one per
  (environment, agent), environment-major (sub-environment ``e * A + i`` is
  agent ``i`` of environment ``e``). Every sub-environment shares the one
  observation and action space (the agents' spaces are the same).
* ``step_wait`` is one jitted call, ``vmap`` over the environments of
  :class:`~formation.env.AutoReset`'s ``step``, on a device state packed into
  a few buffers (:class:`~formation.env.packing.Packer`); observations,
  rewards and flags come back in one transfer. Every ``resample_every``
  steps (and at ``reset``) a second jitted call draws fresh starts for the
  next episodes (AutoReset reuses a stored start until then).
* Episodes are the environments': a sub-environment is ``done`` when its
  environment's episode ends (every agent terminated or truncated), as
  SuperSuit's ``black_death`` path does; an agent that left before gets zero
  observations and reward 0 until then. At an end the info holds SB3's
  ``terminal_observation`` and ``TimeLimit.truncated`` (the agent was
  truncated, not terminated), and the observation returned is the new
  episode's first.
* Costs are reported per episode, not per step: at a sub-environment's
  episode end its info holds ``episode_costs`` (:data:`EPISODE_COSTS`: the
  episode's air used in g, contact events and edge hits of that agent, the
  sums of the functional env's per-step ``air_used_kg``, ``contacts`` and
  ``edge_hits``), what ``policies/train_sb3.py`` logs; the other steps'
  infos are empty dicts (4 096 filled dicts a step were a tenth of SB3 PPO's
  time, ``docs/env.md``, "SB3 benchmark").
* Gymnax-style :class:`~formation.env.params.EnvParams` (reward weights,
  dispersion and noise scales) are traced arguments of every kernel, shared by
  the environments or one value per environment (:meth:`FormationVecEnv.set_params`,
  or ``params=``): a new value never recompiles.
* ``seed(s)`` then ``reset()`` restarts the key stream from ``s``: the same
  seed and actions give the same trajectory.
* Actions are taken as the functional env takes them (``docs/env.md``,
  "Invalid actions": clipped into the box; non-finite or out-of-range motions
  fire nothing).
"""

from __future__ import annotations

import functools

import jax
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from formation.env.actions import N_MOTIONS
from formation.env.autoreset import AutoReset
from formation.env.config import make_config
from formation.env.functional import FormationEnv
from formation.env.kernels import compiler_options
from formation.env.packing import Packer
from formation.env.params import as_params

#: What ``info["episode_costs"]`` holds at an episode's end: name -> (the
#: functional env's per-step info key, scale to the reported unit).
EPISODE_COSTS = {"air_used_g": ("air_used_kg", 1000.0), "contacts": ("contacts", 1.0), "edge_hits": ("edge_hits", 1.0)}

#: Steps between redraws of the next episodes' starts (one extra jitted call each).
RESAMPLE_EVERY = 64


@functools.lru_cache(maxsize=16)
def vec_kernels(env: AutoReset, n_envs: int):
    """Jitted ``reset(key, params) -> (key, buffers, obs)``, ``step(key, buffers,
    actions, params) -> (key, buffers, outputs)`` and ``resample(key, buffers,
    params) -> (key, buffers)`` over ``n_envs`` environments (compiled once per
    env and size; ``params`` is an :class:`~formation.env.params.EnvParams`
    with a leading axis of ``n_envs``, traced: new values never recompile)."""
    _, example = jax.eval_shape(jax.vmap(env.reset), jax.random.split(jax.random.PRNGKey(0), n_envs))
    packer = Packer(example)

    def reset(key, params):
        key, use = jax.random.split(key)
        obs, state = jax.vmap(env.reset)(jax.random.split(use, n_envs), params)
        return key, packer.pack(state), obs

    def step(key, buffers, actions, params):
        key, use = jax.random.split(key)
        state = packer.unpack(buffers)
        obs, state, rew, term, trunc, info = jax.vmap(env.step)(jax.random.split(use, n_envs), state, actions, params)
        outputs = {
            "obs": obs,
            "reward": rew,
            "over": info["episode_done"],
            "final_obs": info["final_obs"],
            "truncated": trunc & ~term,
            "air_used_kg": info["air_used_kg"],
            "collisions": info["collisions"],
            "contacts": info["contacts"],
            "edge_hits": info["edge_hits"],
            "success": info["success"],
        }
        return key, packer.pack(state), outputs

    def resample(key, buffers, params):
        key, use = jax.random.split(key)
        state = packer.unpack(buffers)
        starts = jax.vmap(env.env.reset)(jax.random.split(use, n_envs), params)
        return key, packer.pack(state.replace(next_start=starts))

    # The step with XLA:CPU's older loop emitters (kernels.COMPILER_OPTIONS, as
    # the PettingZoo adapter's step): at 1 024 environments of rendezvous_v1 it
    # compiled in 30 s CPU instead of 48 and ran 6 % less CPU a step (equal to
    # float32 rounding; docs/env.md, "SB3 benchmark"). Reset and resample run
    # rarely: they keep the defaults.
    return jax.jit(reset), jax.jit(step, compiler_options=compiler_options()), jax.jit(resample)


class FormationVecEnv(VecEnv):
    """``n_envs`` environments of a scenario as one SB3 vector env of agents.

    Args:
        scenario: a bundled name, a TOML path or a ``Scenario``.
        n_envs: environments stepped together (``num_envs = n_envs * A``).
        seed: the first key's seed (``seed()`` changes it for the next reset).
        resample_every: steps between redraws of the next starts.
        params: traced env parameters (:meth:`set_params`): ``None``, a dict
            of changes to the defaults or an ``EnvParams``.
        **options: :func:`formation.env.make_config` options (``action_mode``,
            ``max_steps``, reward weights, ``dtype``).
    """

    render_mode = None
    #: Costs come per episode (``info["episode_costs"]`` at its end), not per step.
    reports_episode_costs = True

    def __init__(
        self, scenario="goto_v1", n_envs: int = 16, *, seed: int = 0, resample_every: int = RESAMPLE_EVERY, params=None, **options
    ) -> None:
        self.env = AutoReset(FormationEnv(scenario, make_config(**options)))
        self.n_envs, self.n_agents = int(n_envs), self.env.n_agents
        self.resample_every = int(resample_every)
        low, high = self.env.observation_bounds
        mode = self.env.config.action_mode
        if mode == "motion":
            action_space = spaces.Discrete(N_MOTIONS)
        else:
            action_space = spaces.Box(-1.0 if mode == "wrench" else 0.0, 1.0, self.env.action_shape, np.float32)
        super().__init__(self.n_envs * self.n_agents, spaces.Box(low, high, dtype=np.float32), action_space)
        self._reset_fn, self._step_fn, self._resample_fn = vec_kernels(self.env, self.n_envs)
        self._seed = int(seed)
        self._key = None
        self._buffers = None
        self._actions = None
        self._steps = 0
        self._episode_costs = np.zeros((len(EPISODE_COSTS), self.num_envs))  # this episode's sums so far
        self.set_params(params)

    # --- traced parameters -------------------------------------------------------
    def set_params(self, params=None) -> None:
        """Set the env parameters (gymnax-style, ``docs/env.md``, "Env
        parameters"): ``None`` (the defaults), a dict of changes to the
        defaults (``{"air_cost_per_g": 1.0}``) or an ``EnvParams`` whose
        leaves are scalars (every environment) or ``(n_envs,)`` arrays (one
        value per environment). They are arguments of the compiled kernels, so
        new values never recompile. The reward weights act from the next step;
        the dispersion and noise scales from the next starts drawn (``reset``,
        and every ``resample_every`` steps)."""
        self.params = as_params(self.env.config, params, self.n_envs)

    # --- the VecEnv API ----------------------------------------------------------
    def seed(self, seed: int | None = None):
        """Seed the next ``reset`` (one key for all sub-environments); returns
        SB3's per-sub-environment list (``seed + index``)."""
        seeds = super().seed(seed)
        self._seed = int(seeds[0])
        return seeds

    def reset(self) -> np.ndarray:
        self._key, self._buffers, obs = self._reset_fn(jax.random.PRNGKey(self._seed), self.params)
        self._key, self._buffers = self._resample_fn(self._key, self._buffers, self.params)
        self._steps = 0
        self._episode_costs[:] = 0.0
        self._reset_seeds()
        self._reset_options()
        self._seed += 1  # a later reset without seed() starts a different stream
        return np.array(obs).reshape(self.num_envs, -1)

    def step_async(self, actions) -> None:
        a = np.asarray(actions)
        if self.env.config.action_mode == "motion":
            a = a.reshape(self.n_envs, self.n_agents).astype(np.int32)
        else:
            a = a.reshape((self.n_envs, self.n_agents) + self.env.action_shape).astype(np.float32)
        self._actions = a

    def step_wait(self):
        if self._buffers is None:
            raise RuntimeError("call reset() before step()")
        self._key, self._buffers, out = self._step_fn(self._key, self._buffers, self._actions, self.params)
        self._steps += 1
        if self._steps % self.resample_every == 0:
            self._key, self._buffers = self._resample_fn(self._key, self._buffers, self.params)
        out = jax.device_get(out)
        n = self.num_envs
        obs = np.array(out["obs"]).reshape(n, -1)  # a writable copy (torch warns on read-only arrays)
        reward = out["reward"].reshape(n).astype(np.float32)
        done = np.repeat(out["over"], self.n_agents)
        # The episode's costs, summed per sub-environment here and reported at its end.
        sums = self._episode_costs
        for row, (key, scale) in enumerate(EPISODE_COSTS.values()):
            sums[row] += scale * out[key].reshape(n).astype(np.float64)
        infos = [{} for _ in range(n)]
        if done.any():
            ended = np.flatnonzero(done)
            final = out["final_obs"].reshape(n, -1)[ended]
            trunc = out["truncated"].reshape(n)[ended].tolist()
            costs = sums[:, ended].T.tolist()
            names = tuple(EPISODE_COSTS)
            for j, i in enumerate(ended.tolist()):
                infos[i] = {"terminal_observation": final[j], "TimeLimit.truncated": bool(trunc[j]),
                            "episode_costs": dict(zip(names, costs[j]))}
            sums[:, ended] = 0.0
        return obs, reward, done, infos

    def close(self) -> None:
        self._buffers = None

    # --- attributes (one env object serves every sub-environment) ---------------
    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self, method_name)(*method_args, **method_kwargs)] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))
