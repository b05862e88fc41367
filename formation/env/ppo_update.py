"""The PPO loss and update the pure-JAX trainers share (:mod:`formation.env.ippo`,
:mod:`formation.env.mappo`).

Promises:

* :func:`loss` is the clipped surrogate with per-minibatch normalized
  advantages, the critic's squared error on the GAE returns and an entropy
  bonus, averaged over the valid transitions only (agents already done are
  masked out). The critic reads ``mb["cin"]``, whatever the rollout gave it
  (the own observation, or the global state).
* :func:`make_learn` gives the jitted ``learn(runner, traj, last_value) ->
  (runner, metrics)`` (a :class:`~formation.env.ppo_nets.CountedJit`): GAE, then ``epochs x minibatches`` Adam steps on
  shuffled minibatches with global-norm gradient clipping, in nested
  ``lax.scan`` (one small compile, apart from the rollout's).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from formation.env.ppo_nets import CountedJit, adam_update, clip_by_global_norm, logp_entropy, mlp_apply
from formation.env.ppo_rollout import episode_stats, gae

#: What the update trains on, of the rollout's trajectory.
TRAIN_KEYS = ("obs", "cin", "act", "logp", "valid")


def loss(params, mb, cfg, discrete: bool):
    """``(loss, (policy loss, value loss, entropy))`` of a minibatch."""
    logp, ent = logp_entropy(params, mb["obs"], mb["act"], discrete)
    ratio = jnp.exp(logp - mb["logp"])
    w = mb["valid"].astype(jnp.float32)
    n = jnp.maximum(jnp.sum(w), 1.0)
    adv = mb["adv"]
    mean = jnp.sum(w * adv) / n
    std = jnp.sqrt(jnp.sum(w * (adv - mean) ** 2) / n) + 1e-8
    adv = (adv - mean) / std
    pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv)
    value = mlp_apply(params["critic"], mb["cin"])[:, 0]
    vf = 0.5 * (value - mb["ret"]) ** 2
    total = jnp.sum(w * (pg + cfg.vf_coef * vf - cfg.ent_coef * ent)) / n
    return total, (jnp.sum(w * pg) / n, jnp.sum(w * vf) / n, jnp.sum(w * ent) / n)


def make_learn(cfg, discrete: bool) -> Callable:
    """The jitted ``learn(runner, traj, last_value)`` of PPO with config ``cfg``
    (a :class:`formation.env.ippo.PPOConfig`)."""
    grad_fn = jax.value_and_grad(lambda p, mb: loss(p, mb, cfg, discrete), has_aux=True)

    def learn(runner, traj, last_value):
        adv, ret = gae(traj, last_value, cfg.gamma, cfg.gae_lambda)
        t_len, ba = adv.shape
        n = t_len * ba
        data = {k: traj[k].reshape((n,) + traj[k].shape[2:]) for k in TRAIN_KEYS}
        data["adv"] = adv.reshape(n)
        data["ret"] = ret.reshape(n)
        mb_size = n // cfg.minibatches

        def epoch(carry, key):
            perm = jax.random.permutation(key, n)[: mb_size * cfg.minibatches].reshape(cfg.minibatches, mb_size)

            def minibatch(carry, idx):
                params, opt = carry
                mb = jax.tree.map(lambda x: x[idx], data)
                (total, aux), grads = grad_fn(params, mb)
                grads = clip_by_global_norm(grads, cfg.max_grad_norm)
                params, opt = adam_update(grads, opt, params, cfg.lr)
                return (params, opt), (total, *aux)

            return jax.lax.scan(minibatch, carry, perm)

        key, k_ep = jax.random.split(runner["key"])
        (params, opt), losses = jax.lax.scan(epoch, (runner["params"], runner["opt"]), jax.random.split(k_ep, cfg.epochs))
        total, pg, vf, ent = jax.tree.map(jnp.mean, losses)
        valid = traj["valid"].astype(jnp.float32)
        metrics = {
            **{f"episode_{k}" if k == "return" else k: v for k, v in episode_stats(traj).items()},
            "reward_per_step": jnp.sum(traj["rew"] * valid) / jnp.maximum(jnp.sum(valid), 1.0) / cfg.reward_scale,
            "loss": total,
            "policy_loss": pg,
            "value_loss": vf,
            "entropy": ent,
        }
        return dict(runner, params=params, opt=opt, key=key), metrics

    return CountedJit(learn)
