"""A warm start for the PPO trainers: behaviour cloning of the scenario's own
(classical) controllers in the env's loop (``docs/env.md``, "Training").

Promises:

* :func:`make_teacher` gives the jitted ``teacher(key, env_params) -> data``:
  ``n_envs`` episodes of the env (under ``env_params``, traced, as the
  rollout's runner carries them; ``None`` is the static configuration) flown
  by the scenario's controllers
  (:func:`formation.pipeline.act_stateful`, their state carried as in the
  rollout), each from the start :meth:`FormationEnv.reset` draws with its key.
  The data are, per live agent-step, the agent's env observation, the
  teacher's action in the env's wrench mode (the controller's wrench over the
  reach, clipped to ``[-1, 1]``), the critic's input and the discounted
  return of the env's own reward (air and contact priced) from that step.
* It also returns the teacher's episode records (the keys of
  :data:`formation.env.ppo_rollout.EPISODE_KEYS`, ``(n_envs,)`` each): the
  classical line of the learning curves, in the env's own reward.
* :func:`clone` fits the actor's mean to the teacher's actions and the
  critic to the returns (squared error, Adam), in one jitted ``lax.scan``.
* Only for wrench-mode envs over scenarios whose controllers command
  wrenches (``ValueError`` otherwise).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from formation import pipeline
from formation.env.actions import wrench_reach
from formation.env.costs import COST_KEYS
from formation.env.functional import FormationEnv
from formation.env.ppo_nets import adam_init, adam_update, clip_by_global_norm, mlp_apply
from formation.env.ppo_rollout import critic_input
from formation.scenario import plan, sample

#: What the teacher's data hold, per agent-step (and ``ret``).
TRAIN_KEYS = ("obs", "act", "cin", "valid")


def make_teacher(env: FormationEnv, n_envs: int, gamma: float, reward_scale: float, critic: str) -> Callable:
    """The jitted ``teacher(key)`` (see the module docstring)."""
    if env.config.action_mode != "wrench" or plan(env.scenario).output != "wrench":
        raise ValueError("behaviour cloning needs the wrench action mode and wrench-commanding controllers")
    scenario, dtype = env.scenario, env.dtype

    def episode(key, env_params):
        # The run env.reset(key) draws (the same at dispersion scale 1: the
        # controllers' own values of the run, e.g. their targets).
        _, _, run = sample(scenario, jax.random.split(key)[0], dtype=dtype)
        obs, state = env.reset(key, env_params)

        def body(carry, k):
            obs, state, cs = carry
            k_sense, k_step = jax.random.split(k)
            raw, ctx = pipeline.perceive(scenario, state.world_params, state.world, state.timeline, key=k_sense)
            wrench_n, cs = pipeline.act_stateful(scenario, run, raw, ctx, state.timeline, cs, dtype=dtype)
            act = jnp.clip(wrench_n / wrench_reach(state.world_params.slider.thrusters), -1.0, 1.0)
            cin = critic_input(env, critic, obs[None], jax.tree.map(lambda x: x[None], state))[0]
            obs2, state2, rew, _, _, info = env.step(k_step, state, act, env_params)
            live = ~state.done
            costs = {k: jnp.where(live, info[k], 0.0) for k in COST_KEYS}
            return (obs2, state2, cs), dict(obs=obs, act=act, cin=cin, rew=rew * reward_scale, valid=live,
                                            success=info["success"], **costs)

        cs0 = pipeline.init_controller_state(scenario, run, dtype=dtype)
        _, tr = jax.lax.scan(body, (obs, state, cs0), jax.random.split(key, env.max_steps))

        def back(g, x):  # discounted return; a done agent earns 0 from then on
            g = x["rew"] + gamma * g
            return g, g

        _, ret = jax.lax.scan(back, jnp.zeros_like(tr["rew"][0]), tr, reverse=True)
        record = {k: jnp.mean(jnp.sum(tr[k], axis=0)) for k in COST_KEYS}
        record |= {"return": jnp.mean(jnp.sum(tr["rew"], axis=0)) / reward_scale, "success": jnp.any(tr["success"]).astype(jnp.float32),
                   "length": jnp.sum(jnp.any(tr["valid"], axis=-1)).astype(jnp.float32)}
        return {k: tr[k] for k in TRAIN_KEYS} | {"ret": ret}, record

    def teacher(key, env_params=None):
        data, record = jax.vmap(episode, in_axes=(0, None))(jax.random.split(key, n_envs), env_params)  # (B, T, A, ...)
        return {k: v.reshape((-1,) + v.shape[3:]) for k, v in data.items()}, record

    return jax.jit(teacher)


def clone(params: dict, data: dict, *, steps: int, batch: int, lr: float, key, max_grad_norm: float = 1.0):
    """``(params, losses (steps, 2))`` after ``steps`` Adam steps of behaviour
    cloning (actor mean on ``data["act"]``) and value regression (critic on
    ``data["ret"]``), over the valid samples of ``data``."""

    def loss(p, mb):
        w = mb["valid"].astype(jnp.float32)
        n = jnp.maximum(jnp.sum(w), 1.0)
        bc = jnp.sum(w * jnp.sum((mlp_apply(p["actor"], mb["obs"]) - mb["act"]) ** 2, axis=-1)) / n
        vf = jnp.sum(w * (mlp_apply(p["critic"], mb["cin"])[:, 0] - mb["ret"]) ** 2) / n
        return bc + 0.5 * vf, (bc, vf)

    grad = jax.grad(loss, has_aux=True)
    data = {k: jnp.asarray(data[k]) for k in (*TRAIN_KEYS, "ret")}
    n = data["obs"].shape[0]

    @jax.jit
    def run(params, data, key):
        def one(carry, k):
            p, opt = carry
            idx = jax.random.randint(k, (batch,), 0, n)
            g, aux = grad(p, jax.tree.map(lambda x: x[idx], data))
            p, opt = adam_update(clip_by_global_norm(g, max_grad_norm), opt, p, lr)
            return (p, opt), jnp.stack(aux)

        (p, _), losses = jax.lax.scan(one, (params, adam_init(params)), jax.random.split(key, steps))
        return p, losses

    return run(params, data, key)
