"""Independent PPO with parameter sharing, in pure JAX, on the functional env.

Promises:

* :func:`train` runs PPO (clipped surrogate, GAE, value loss, entropy bonus,
  global-norm gradient clipping, hand-written Adam) on
  ``AutoReset(FormationEnv)`` ``vmap``-ed over ``n_envs`` environments. Every
  agent acts from its own observation with one shared actor and one shared
  critic (IPPO; ``docs/env.md``); ``critic="central"`` gives the critic the
  global state instead (:mod:`formation.env.mappo`). The pieces are shared:
  networks and Adam in :mod:`formation.env.ppo_nets`, the rollout and GAE in
  :mod:`formation.env.ppo_rollout`, the loss and update in
  :mod:`formation.env.ppo_update`.
* An iteration is two jitted calls, each compiled once: the rollout
  (``n_steps`` env steps in a ``lax.scan``) and the update (``epochs x
  minibatches`` Adam steps). The rollout is also the evaluator
  (:func:`evaluate`: greedy and random policies), and the first runner is
  built from shapes (no reset is compiled apart), so a training compiles the
  env step once.
* Transitions of agents already done are masked out of the loss. Truncation
  is treated as termination (no bootstrap).
* Every iteration logs the mean return, success, length, air used (g),
  contact impulses, bumper impulses and impact speed of the episodes that
  ended in it (per agent; :mod:`formation.env.costs`).
* :func:`save` / :func:`load` write and read the actor as ``.npz`` (weights
  plus metadata: action mode, observation size, the scenario's table size and
  wrench reach; :mod:`formation.controllers.weights`), which
  :mod:`formation.controllers.trained` loads as the ``trained`` policy.
* Deterministic for a given seed.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Callable

import jax
import numpy as np

from formation.controllers import weights
from formation.env.actions import wrench_reach
from formation.env.functional import FormationEnv
from formation.env.ppo_nets import adam_init, greedy_action, init_params
from formation.env.ppo_rollout import EPISODE_KEYS, EXPLORE, GREEDY, RANDOM, blank_runner, critic_size, make_rollout
from formation.env.ppo_update import make_learn
from formation.params import paper_thrusters

__all__ = ["EXPLORE", "GREEDY", "RANDOM", "PPOConfig", "evaluate", "greedy_action", "init_runner", "load",
           "make_iteration", "make_trainer", "save", "train"]


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters (defaults tuned for ``goto_v1`` in the wrench mode).

    Attributes:
        n_envs: environments stepped in parallel.
        n_steps: control steps per environment per iteration.
        iterations: training iterations.
        epochs: passes over each rollout.
        minibatches: minibatches per epoch.
        lr: Adam step size.
        gamma: discount per control step.
        gae_lambda: GAE lambda.
        clip: PPO ratio clip.
        vf_coef: value-loss weight.
        ent_coef: entropy bonus weight.
        max_grad_norm: global gradient-norm clip.
        hidden: hidden layer widths (tanh).
        init_log_std: initial log-std of the Gaussian policy.
        reward_scale: rewards are multiplied by this for learning.
        seed: PRNG seed.
    """

    n_envs: int = 64
    n_steps: int = 32
    iterations: int = 60
    epochs: int = 4
    minibatches: int = 4
    lr: float = 1e-3
    gamma: float = 0.98
    gae_lambda: float = 0.95
    clip: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    hidden: tuple[int, ...] = (64, 64)
    init_log_std: float = -0.5
    reward_scale: float = 0.1
    seed: int = 0


# --- training --------------------------------------------------------------------------

#: Which critic each trainer uses (:func:`formation.env.ppo_rollout.critic_input`).
CRITIC = "local"


@functools.lru_cache(maxsize=None)
def _fresh(obs_size: int, critic_in: int, action_mode: str, act_dim: int, hidden: tuple[int, ...], init_log_std: float):
    """The jitted ``seed -> (params, opt, key)`` of a network shape: one small
    program (drawn op by op it was dozens, one per layer shape)."""

    def fresh(seed):
        k_params, key = jax.random.split(jax.random.PRNGKey(seed))
        params = init_params(k_params, obs_size, critic_in, action_mode, act_dim, hidden, init_log_std)
        return params, adam_init(params), key

    return jax.jit(fresh)


def init_runner(env: FormationEnv, cfg: PPOConfig, critic: str = CRITIC) -> dict:
    """Fresh parameters, optimizer and a blank runner (every environment done:
    the first rollout starts them). The parameters come from one small
    program per network shape; the runner from shapes alone."""
    act_dim = int(np.prod(env.action_shape)) or 1
    fresh = _fresh(env.obs_size, critic_size(env, critic), env.config.action_mode, act_dim, tuple(cfg.hidden), float(cfg.init_log_std))
    params, opt, key = fresh(np.uint32(cfg.seed))
    return blank_runner(env, params, opt, cfg.n_envs, key)


def make_trainer(env: FormationEnv, cfg: PPOConfig, critic: str = CRITIC, teacher: bool = False) -> tuple[Callable, Callable]:
    """``(rollout, learn)``: the two jitted halves of an iteration
    (:func:`formation.env.ppo_rollout.make_rollout`, :func:`formation.env.ppo_update.make_learn`).
    ``teacher=True`` gives the rollout the classical controllers' mode that
    the behaviour-cloning teacher flies (:func:`formation.env.imitate.make_teacher`):
    the same program then serves the teacher, training and evaluation."""
    rollout = make_rollout(env, cfg.n_envs, cfg.n_steps, cfg.reward_scale, critic, teacher=teacher)
    return rollout, make_learn(cfg, env.config.action_mode == "motion")


def make_iteration(env: FormationEnv, cfg: PPOConfig, critic: str = CRITIC) -> Callable:
    """``iteration(runner) -> (runner, metrics)``: one rollout then one update."""
    rollout, learn = make_trainer(env, cfg, critic)

    def iteration(runner):
        runner, traj, last_value = rollout(runner, EXPLORE)
        return learn(runner, traj, last_value)

    return iteration


def train(env: FormationEnv, cfg: PPOConfig = PPOConfig(), *, log: Callable[[int, dict], None] | None = None,
          critic: str = CRITIC, trainer=None, runner: dict | None = None, time_budget_s: float | None = None):
    """Train; returns ``(params, history)`` with ``history`` a dict of per-iteration
    NumPy arrays: ``episode_return``, ``success``, ``length``, ``air_used_g``,
    ``contacts``, ``edge_hits``, ``impact_speed_m_s`` (means over the episodes
    that ended in the iteration, NaN if none; the cost ones per agent),
    ``episodes``, the losses, ``env_steps`` (cumulative) and ``wall_s``.

    ``trainer`` reuses the ``(rollout, learn)`` of :func:`make_trainer`;
    ``runner`` starts from it (e.g. cloned parameters) instead of
    :func:`init_runner`; ``time_budget_s`` stops after the iteration that
    passes that much wall time."""
    rollout, learn = trainer or make_trainer(env, cfg, critic)
    runner = runner if runner is not None else init_runner(env, cfg, critic)
    history: dict[str, list] = {}
    t0 = time.perf_counter()
    for i in range(cfg.iterations):
        runner, traj, last_value = rollout(runner, EXPLORE)
        runner, m = learn(runner, traj, last_value)
        m = {k: float(v) for k, v in jax.device_get(m).items()}
        m["env_steps"] = (i + 1) * cfg.n_envs * cfg.n_steps
        m["wall_s"] = time.perf_counter() - t0
        for k, v in m.items():
            history.setdefault(k, []).append(v)
        if log is not None:
            log(i, m)
        if time_budget_s is not None and m["wall_s"] > time_budget_s:
            break
    return runner["params"], {k: np.asarray(v) for k, v in history.items()}


def evaluate(env: FormationEnv, cfg: PPOConfig, params: dict, *, n_episodes: int, mode: int = GREEDY, seed: int = 10_000,
             critic: str = CRITIC, rollout=None) -> dict:
    """Episode records (:data:`formation.env.ppo_rollout.EPISODE_KEYS`, arrays of
    ``n_episodes``) of the greedy (``mode=GREEDY``) or random (``RANDOM``)
    policy: the first episode of every environment of fresh runners, with the
    training's compiled rollout (``rollout``, or a new one)."""
    rollout = rollout or make_rollout(env, cfg.n_envs, cfg.n_steps, cfg.reward_scale, critic)
    chunks = -(-(env.max_steps + 1) // cfg.n_steps)
    out: dict[str, list] = {k: [] for k in EPISODE_KEYS}
    got, r = 0, 0
    while got < n_episodes:
        runner = init_runner(env, dataclasses.replace(cfg, seed=seed + r), critic)
        runner["params"] = params
        first = {k: np.full(cfg.n_envs, np.nan) for k in EPISODE_KEYS}
        for _ in range(chunks):
            runner, traj, _ = rollout(runner, mode)
            tr = jax.device_get({k: traj[k] for k in ("ep_done", *(f"ep_{k}" for k in EPISODE_KEYS))})
            for t in range(cfg.n_steps):
                new = tr["ep_done"][t] & np.isnan(first["return"])
                for k in EPISODE_KEYS:
                    first[k] = np.where(new, tr[f"ep_{k}"][t], first[k])
        for k in EPISODE_KEYS:
            out[k].extend(first[k].tolist())
        got += cfg.n_envs
        r += 1
    return {k: np.asarray(v[:n_episodes]) for k, v in out.items()}


# --- files -------------------------------------------------------------------------------


def save(path, params: dict, env: FormationEnv, cfg: PPOConfig | None = None, extra: dict | None = None) -> None:
    """Write the actor to ``path`` in the :mod:`formation.controllers.weights`
    format, with a ``meta`` of action mode, obs size, table size, wrench reach,
    scenario and config."""
    meta = {
        "action_mode": env.config.action_mode,
        "obs_size": env.obs_size,
        "n_slots": env.n_slots,
        "table_size_m": list(env.scenario.table.size_m),
        "wrench_reach": [float(v) for v in np.asarray(wrench_reach(paper_thrusters()))],
        "duration_s": env.duration_s,
        "scenario": env.scenario.name,
        "config": dataclasses.asdict(cfg) if cfg is not None else None,
        **(extra or {}),
    }
    weights.write(path, params["actor"], meta)


#: Read a file written by :func:`save`: ``(actor layers, meta)``.
load = weights.read
