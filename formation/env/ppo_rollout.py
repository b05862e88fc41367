"""Rollouts and advantages for the pure-JAX PPO trainers (:mod:`formation.env.ippo`,
:mod:`formation.env.mappo`): one compiled rollout for training, evaluation and
the random baseline.

Promises:

* :func:`make_rollout` gives ``rollout(runner, mode) -> (runner, traj,
  last_value)``, a :class:`~formation.env.ppo_nets.CountedJit` (its
  ``traces`` counts the programs it made): ``n_steps`` steps of ``AutoReset(env)`` ``vmap``-ed over
  ``n_envs`` environments in one ``lax.scan``. ``mode`` is traced (one compile
  serves all three): :data:`EXPLORE` samples the policy, :data:`GREEDY` takes
  its mean or argmax, :data:`RANDOM` the uniform policy of the action space.
* The critic sees :func:`critic_input`: the agent's own observation
  (``"local"``, IPPO) or the global state (:meth:`FormationEnv.state_vector`)
  with the agent's one-hot index (``"central"``, MAPPO).
* Every step records, per environment, whether an episode ended
  (``ep_done``) and that episode's return, success and costs (``ep_*``: per
  agent means of the episode's sums of :data:`formation.env.costs.COST_KEYS`),
  so that every training log has air, contacts and edge hits.
* :func:`blank_runner` is a runner whose environments are all done, built
  from shapes alone (no compile): the rollout's first step starts every
  environment from the start it draws. Its placeholder transitions are
  masked (``valid`` False) and never counted as episodes.
* The env's :class:`~formation.env.params.EnvParams` travel in the runner
  (``runner["env_params"]``, traced; :meth:`FormationEnv.default_params`
  unless given), so the compiled rollout does not depend on the reward's
  weights or the dispersion scales: a training with other prices (``--reward``)
  reuses the program (the persistent cache's entry) instead of compiling
  its own.
* ``make_rollout(..., teacher=True)`` adds a fourth mode, :data:`TEACHER`:
  the scenario's classical controllers act (:mod:`formation.env.classical`,
  under a ``lax.cond`` on the traced mode, so the other modes do not run
  them), each environment's episode drawn and keyed from its own key
  (``runner["teacher"]["keys"]``, the controllers' state in
  ``runner["teacher"]["cs"]``). The behaviour-cloning teacher
  (:func:`formation.env.imitate.make_teacher`) flies it, so a training with
  the warm start compiles one program with the env step in it, not two. A
  runner without a teacher entry gets a blank one (and loses it again), so
  training and evaluation call it as the plain rollout; its other modes
  fly as the plain rollout's (the same values, ``tests/env/test_training.py``).
* :func:`gae` is generalized advantage estimation with ``done`` cutting the
  bootstrap (truncation is treated as termination).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from formation.env import classical
from formation.env.autoreset import AutoReset
from formation.env.costs import COST_KEYS
from formation.env.functional import FormationEnv
from formation.env.ppo_nets import CountedJit, greedy_action, logp_entropy, mlp_apply, random_action, sample_action

#: Rollout modes (a traced int32); TEACHER only in a rollout made with ``teacher=True``.
EXPLORE, GREEDY, RANDOM, TEACHER = 0, 1, 2, 3
#: ``fold_in`` tag of the key that redraws the next episodes' starts each rollout.
RESAMPLE_TAG = 0x5EED
#: What an episode record holds, per environment (means over the agents).
EPISODE_KEYS = ("return", "success", "length", *COST_KEYS)
CRITICS = ("local", "central")


def critic_size(env: FormationEnv, critic: str) -> int:
    if critic not in CRITICS:
        raise ValueError(f"critic must be one of {CRITICS}, got {critic!r}")
    return env.obs_size if critic == "local" else env.state_size + env.n_agents


def critic_input(env: FormationEnv, critic: str, obs, state):
    """``(B, A, C)`` critic inputs of a batch of environments: ``obs`` ``(B, A, D)``
    itself (``local``), or the global state and a one-hot agent index (``central``)."""
    if critic == "local":
        return obs
    b, a = obs.shape[:2]
    s = jax.vmap(env.state_vector)(state).astype(jnp.float32)  # (B, S)
    eye = jnp.broadcast_to(jnp.eye(a, dtype=jnp.float32), (b, a, a))
    return jnp.concatenate([jnp.broadcast_to(s[:, None, :], (b, a, s.shape[-1])), eye], axis=-1)


def blank_runner(env: FormationEnv, params, opt, n_envs: int, key, env_params=None) -> dict:
    """A runner with every environment done (zeros of the right shapes), flying
    ``env_params`` (default: the env's static configuration as arrays)."""
    venv = AutoReset(env)
    obs_s, state_s = jax.eval_shape(jax.vmap(venv.reset), jax.random.split(jax.random.PRNGKey(0), n_envs))
    # NumPy zeros: host arrays need no program (jnp.zeros compiles one per shape).
    zeros = lambda s: np.zeros(s.shape, s.dtype)  # noqa: E731
    state = jax.tree.map(zeros, state_s).replace(done=np.ones(state_s.done.shape, bool))
    acc = {k: np.zeros((n_envs, env.n_agents), np.float32) for k in COST_KEYS}
    acc["success"] = np.zeros((n_envs,), bool)
    env_params = env.default_params() if env_params is None else env_params
    return {"params": params, "opt": opt, "obs": jax.tree.map(zeros, obs_s), "state": state, "key": key, "acc": acc,
            "env_params": env_params}


def make_rollout(env: FormationEnv, n_envs: int, n_steps: int, reward_scale: float, critic: str,
                 teacher: bool = False) -> Callable:
    """The jitted ``rollout(runner, mode)`` (see the module docstring)."""
    venv = AutoReset(env)
    mode_name = env.config.action_mode
    discrete = mode_name == "motion"
    b, a = n_envs, env.n_agents
    if teacher:
        classical.check(env)
        step_v = jax.vmap(venv.step_keyed, in_axes=(0, 0, 0, None))  # the step key chosen per mode
    else:
        step_v = jax.vmap(venv.step, in_axes=(0, 0, 0, None))  # one EnvParams for every environment

    def body(carry, _):
        params, obs, state, key, acc, mode, env_params, tch = carry
        key, k_act, k_env, k_rand = jax.random.split(key, 4)
        flat_obs = obs.reshape(b * a, -1)
        sampled, _ = sample_action(params, flat_obs, k_act, discrete)
        rand = random_action(k_rand, sampled.shape, mode_name)
        greedy = greedy_action(params["actor"], flat_obs, discrete).astype(rand.dtype)
        act = jnp.where(mode == EXPLORE, sampled.astype(rand.dtype), jnp.where(mode == GREEDY, greedy, rand))
        if teacher:
            t_keys, cs = tch
            run, cs0 = classical.start(env, b)  # constants of the program
            is_t = mode == TEACHER
            k_sense, k_teach = classical.step_keys(env, t_keys, state.step)
            t_act, cs = jax.lax.cond(is_t, lambda: classical.action(env, run, state, cs, k_sense),
                                     lambda: (jnp.zeros((b, a) + env.action_shape, env.dtype), cs))
            act = jnp.where(is_t, t_act.reshape(act.shape).astype(rand.dtype), act)
        logp, _ = logp_entropy(params, flat_obs, act, discrete)  # of the action taken, whatever the mode
        valid = ~state.done.reshape(b * a)
        # A blank runner's placeholder state has no meaningful global state
        # (0/0 in its normalization): zero it, so no NaN reaches a gradient.
        cin = jnp.where(valid[:, None], critic_input(env, critic, obs, state).reshape(b * a, -1), 0.0)
        value = mlp_apply(params["critic"], cin)[:, 0]
        env_act = act.reshape((b, a) + act.shape[1:])
        if teacher:  # AutoReset.step's own key, or the teacher's
            k_step = jax.vmap(lambda k: jax.random.split(k)[0])(jax.random.split(k_env, b))
            obs2, state2, rew, term, trunc, info = step_v(jnp.where(is_t, k_teach, k_step), state, env_act, env_params)
        else:
            obs2, state2, rew, term, trunc, info = step_v(jax.random.split(k_env, b), state, env_act, env_params)
        done = (term | trunc).reshape(b * a)
        # Episode records: a placeholder (blank) state has step 0 and is never an episode.
        live = ~state.done  # (B, A)
        acc = {k: acc[k] + jnp.where(live, info[k], 0.0) for k in COST_KEYS} | {"success": acc["success"] | info["success"]}
        finished = info["episode_done"] & (state.step > 0)
        record = {k: jnp.mean(acc[k], axis=-1) for k in COST_KEYS}
        record |= {"return": jnp.mean(info["episode_return"], axis=-1), "success": acc["success"].astype(jnp.float32),
                   "length": (state.step + 1).astype(jnp.float32)}
        over = info["episode_done"][:, None]
        acc = {k: jnp.where(over, 0.0, acc[k]) for k in COST_KEYS} | {"success": acc["success"] & ~info["episode_done"]}
        if teacher:  # a new episode starts the controllers afresh
            cs = jax.tree.map(lambda c0, c: jnp.where(info["episode_done"].reshape((b,) + (1,) * (c.ndim - 1)), c0, c), cs0, cs)
            tch = (t_keys, cs)
        tr = dict(obs=flat_obs, cin=cin, act=act, logp=logp, value=value, rew=rew.reshape(b * a) * reward_scale,
                  done=done, valid=valid, ep_done=finished, **{f"ep_{k}": v for k, v in record.items()})
        return (params, obs2, state2, key, acc, mode, env_params, tch), tr

    def rollout(runner, mode):
        params, obs, state, key = runner["params"], runner["obs"], runner["state"], runner["key"]
        # A new start per environment for the episodes that begin in this
        # rollout (a key folded from the runner's, which stays as it was).
        k_next = jax.random.fold_in(key, RESAMPLE_TAG)
        env_params = runner["env_params"]
        starts = jax.random.split(k_next, b)
        tch = None
        if teacher:  # the teacher's episodes start from their own keys
            mode = jnp.asarray(mode, jnp.int32)
            tch_keys = runner["teacher"]["keys"]
            starts = jnp.where(mode == TEACHER, tch_keys, starts)
            tch = (tch_keys, runner["teacher"]["cs"])
        state = jax.vmap(venv.resample, in_axes=(0, 0, None))(starts, state, env_params)
        init = (params, obs, state, key, runner["acc"], jnp.asarray(mode, jnp.int32), env_params, tch)
        (params, obs, state, key, acc, _, _, tch), traj = jax.lax.scan(body, init, None, length=n_steps)
        last_value = mlp_apply(params["critic"], critic_input(env, critic, obs, state).reshape(b * a, -1))[:, 0]
        # An agent done before the last step has its later transitions masked;
        # the bootstrap value is cut by `done`.
        out = dict(runner, obs=obs, state=state, key=key, acc=acc)
        if teacher:
            out["teacher"] = dict(runner["teacher"], cs=tch[1])
        return out, traj, last_value

    jitted = CountedJit(rollout)
    if not teacher:
        return jitted
    return TeacherRollout(jitted, classical.blank(env, n_envs), n_envs=n_envs, n_steps=n_steps,
                          reward_scale=reward_scale, critic=critic)


class TeacherRollout:
    """A rollout with the :data:`TEACHER` mode (``make_rollout(..., teacher=True)``):
    its shapes (``n_envs``, ``n_steps``, ``reward_scale``, ``critic``) as
    attributes; a runner without a ``"teacher"`` entry gets a blank one for
    the call (and the result loses it), so trainers and evaluators call it
    as the plain rollout."""

    teacher = True

    def __init__(self, jitted: CountedJit, blank: dict, **shape):
        self._jitted, self._blank = jitted, blank
        self.__dict__.update(shape)

    @property
    def traces(self) -> int:
        return self._jitted.traces

    def __call__(self, runner, mode):
        if "teacher" in runner:
            return self._jitted(runner, mode)
        out, traj, last_value = self._jitted(dict(runner, teacher=self._blank), mode)
        out.pop("teacher")
        return out, traj, last_value


def gae(traj, last_value, gamma: float, lam: float):
    """``(advantages, returns)`` of a trajectory (``(T, B*A)`` arrays)."""

    def body(carry, x):
        next_value, next_adv = carry
        nonterminal = 1.0 - x["done"].astype(jnp.float32)
        delta = x["rew"] + gamma * next_value * nonterminal - x["value"]
        adv = delta + gamma * lam * nonterminal * next_adv
        return (x["value"], adv), adv

    xs = {k: traj[k] for k in ("done", "rew", "value")}
    _, adv = jax.lax.scan(body, (last_value, jnp.zeros_like(last_value)), xs, reverse=True)
    return adv, adv + traj["value"]


def episode_stats(traj) -> dict:
    """Means over the episodes that ended in ``traj`` of its ``ep_*`` records
    (``episodes``: how many; NaN where none), as scalars."""
    w = traj["ep_done"].astype(jnp.float32)
    n = jnp.sum(w)
    out = {k: jnp.where(n > 0, jnp.sum(w * traj[f"ep_{k}"]) / jnp.maximum(n, 1.0), jnp.nan) for k in EPISODE_KEYS}
    out["episodes"] = n
    return out
