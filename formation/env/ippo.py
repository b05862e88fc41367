"""Independent PPO with parameter sharing, in pure JAX, on the functional env.

Promises:

* :func:`train` runs PPO (clipped surrogate, GAE, value loss, entropy bonus,
  global-norm gradient clipping, hand-written Adam) on
  ``AutoReset(FormationEnv)`` ``vmap``-ed over ``n_envs`` environments. Every
  agent acts from its own observation with one shared actor and one shared
  critic (IPPO; ``docs/env.md``). One iteration (rollout of ``n_steps`` +
  ``epochs x minibatches`` updates) is a single jitted function, compiled once.
* Continuous modes (``wrench``, ``duty``) use a diagonal Gaussian with a
  state-independent log-std (actions clipped by the env); ``motion`` uses a
  categorical over the seven directed motions.
* Transitions of agents already done (terminated earlier in the episode) are
  masked out of the loss. Truncation is treated as termination (no
  bootstrap; episodes here are short).
* :func:`save` / :func:`load` write and read the actor as ``.npz`` (weights
  plus metadata: action mode, observation size, the scenario's table size and
  wrench reach; :mod:`formation.controllers.weights`), which
  :mod:`formation.controllers.trained` loads as the ``trained`` policy.
* Deterministic for a given seed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from formation.controllers import weights
from formation.env.actions import N_MOTIONS, wrench_reach
from formation.env.functional import AutoReset, FormationEnv
from formation.params import paper_thrusters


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


# --- a small MLP ----------------------------------------------------------------


def mlp_init(key, sizes: tuple[int, ...], last_scale: float = 1.0) -> list[dict]:
    """Layers ``[{"w": (in, out), "b": (out,)}]`` with scaled-normal weights."""
    layers = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, n_in, n_out) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        scale = last_scale if i == len(sizes) - 2 else 1.0
        w = (jax.random.normal(k, (n_in, n_out), jnp.float32) * float(scale / np.sqrt(n_in))).astype(jnp.float32)
        layers.append({"w": w, "b": jnp.zeros((n_out,), jnp.float32)})
    return layers


def mlp_apply(layers: list[dict], x):
    """tanh hidden layers, linear output."""
    for layer in layers[:-1]:
        x = jnp.tanh(x @ layer["w"] + layer["b"])
    return x @ layers[-1]["w"] + layers[-1]["b"]


def init_params(key, obs_size: int, action_mode: str, act_dim: int, cfg: PPOConfig) -> dict:
    """Actor, critic and (continuous modes) log-std."""
    ka, kc = jax.random.split(key)
    out = N_MOTIONS if action_mode == "motion" else act_dim
    params = {
        "actor": mlp_init(ka, (obs_size, *cfg.hidden, out), last_scale=0.01),
        "critic": mlp_init(kc, (obs_size, *cfg.hidden, 1), last_scale=1.0),
    }
    if action_mode != "motion":
        params["log_std"] = jnp.full((act_dim,), cfg.init_log_std, jnp.float32)
    return params


# --- distributions ----------------------------------------------------------------


def _logp_entropy(params, obs, actions, discrete: bool):
    out = mlp_apply(params["actor"], obs)
    if discrete:
        logp_all = jax.nn.log_softmax(out)
        logp = jnp.take_along_axis(logp_all, actions[..., None].astype(jnp.int32), axis=-1)[..., 0]
        ent = -jnp.sum(jnp.exp(logp_all) * logp_all, axis=-1)
        return logp, ent
    log_std = params["log_std"]
    z = (actions - out) / jnp.exp(log_std)
    logp = jnp.sum(-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi), axis=-1)
    ent = jnp.sum(log_std + 0.5 * math.log(2 * math.pi * math.e)) * jnp.ones(out.shape[:-1], out.dtype)
    return logp, ent


def sample_action(params, obs, key, discrete: bool):
    """Sample actions and their log-probabilities for a batch of observations."""
    out = mlp_apply(params["actor"], obs)
    if discrete:
        a = jax.random.categorical(key, out)
    else:
        a = out + jnp.exp(params["log_std"]) * jax.random.normal(key, out.shape)
    logp, _ = _logp_entropy(params, obs, a, discrete)
    return a, logp


def greedy_action(actor: list[dict], obs, discrete: bool):
    """The deterministic action: the Gaussian's mean (clipped) or the argmax."""
    out = mlp_apply(actor, obs)
    return jnp.argmax(out, axis=-1) if discrete else jnp.clip(out, -1.0, 1.0)


# --- Adam -----------------------------------------------------------------------------


def adam_init(params):
    zeros = jax.tree.map(jnp.zeros_like, params)
    return {"m": zeros, "v": zeros, "t": jnp.zeros((), jnp.int32)}


def adam_update(grads, opt, params, lr, b1=0.9, b2=0.999, eps=1e-8):
    t = opt["t"] + 1
    m = jax.tree.map(lambda m, g: b1 * m + (1 - b1) * g, opt["m"], grads)
    v = jax.tree.map(lambda v, g: b2 * v + (1 - b2) * g * g, opt["v"], grads)
    tf = t.astype(jnp.float32)  # a weak float ** int32 would be float64 under x64
    c1, c2 = 1 - jnp.float32(b1) ** tf, 1 - jnp.float32(b2) ** tf
    mhat = jax.tree.map(lambda m: m / c1, m)
    vhat = jax.tree.map(lambda v: v / c2, v)
    params = jax.tree.map(lambda p, m, v: p - lr * m / (jnp.sqrt(v) + eps), params, mhat, vhat)
    return params, {"m": m, "v": v, "t": t}


def clip_by_global_norm(grads, max_norm):
    norm = jnp.sqrt(sum(jnp.sum(g * g) for g in jax.tree.leaves(grads)))
    scale = jnp.minimum(1.0, max_norm / (norm + 1e-8))
    return jax.tree.map(lambda g: g * scale, grads)


# --- training --------------------------------------------------------------------------

#: ``fold_in`` tag of the key that redraws the next episodes' starts each iteration.
RESAMPLE_TAG = 0x5EED


def make_iteration(env: FormationEnv, cfg: PPOConfig) -> Callable:
    """The jitted ``iteration(runner) -> (runner, metrics)`` of PPO on ``env``."""
    venv = AutoReset(env)
    discrete = env.config.action_mode == "motion"
    b, t_len, a = cfg.n_envs, cfg.n_steps, env.n_agents
    step_v = jax.vmap(venv.step)

    def rollout(runner):
        def body(carry, _):
            params, obs, state, key, ep_ret_sum, ep_count = carry
            key, k_act, k_env = jax.random.split(key, 3)
            flat_obs = obs.reshape(b * a, -1)
            act, logp = sample_action(params, flat_obs, k_act, discrete)
            value = mlp_apply(params["critic"], flat_obs)[:, 0]
            valid = ~state.done.reshape(b * a)
            env_act = act.reshape((b, a) + act.shape[1:])
            obs2, state2, rew, term, trunc, info = step_v(jax.random.split(k_env, b), state, env_act)
            done = (term | trunc).reshape(b * a)
            finished = info["episode_done"]
            ep_ret = jnp.mean(info["episode_return"], axis=-1)
            ep_ret_sum = ep_ret_sum + jnp.sum(jnp.where(finished, ep_ret, 0.0))
            ep_count = ep_count + jnp.sum(finished, dtype=jnp.int32)
            tr = dict(obs=flat_obs, act=act, logp=logp, value=value, rew=rew.reshape(b * a) * cfg.reward_scale, done=done, valid=valid)
            return (params, obs2, state2, key, ep_ret_sum, ep_count), tr

        params, obs, state, key = runner["params"], runner["obs"], runner["state"], runner["key"]
        # A new start per environment for the episodes that begin in this
        # iteration (a key folded from the runner's, which stays as it was).
        k_next = jax.random.fold_in(key, RESAMPLE_TAG)
        state = jax.vmap(venv.resample)(jax.random.split(k_next, b), state)
        init = (params, obs, state, key, jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32))
        (params, obs, state, key, ret_sum, count), traj = jax.lax.scan(body, init, None, length=t_len)
        last_value = mlp_apply(params["critic"], obs.reshape(b * a, -1))[:, 0]
        # An agent done before the last step has its later transitions masked;
        # the bootstrap value is cut by `done`.
        return dict(runner, obs=obs, state=state, key=key), traj, last_value, ret_sum, count

    def gae(traj, last_value):
        def body(carry, x):
            next_value, next_adv = carry
            nonterminal = 1.0 - x["done"].astype(jnp.float32)
            delta = x["rew"] + cfg.gamma * next_value * nonterminal - x["value"]
            adv = delta + cfg.gamma * cfg.gae_lambda * nonterminal * next_adv
            return (x["value"], adv), adv

        _, adv = jax.lax.scan(body, (last_value, jnp.zeros_like(last_value)), traj, reverse=True)
        return adv, adv + traj["value"]

    def loss_fn(params, mb):
        logp, ent = _logp_entropy(params, mb["obs"], mb["act"], discrete)
        ratio = jnp.exp(logp - mb["logp"])
        w = mb["valid"].astype(jnp.float32)
        n = jnp.maximum(jnp.sum(w), 1.0)
        adv = mb["adv"]
        mean = jnp.sum(w * adv) / n
        std = jnp.sqrt(jnp.sum(w * (adv - mean) ** 2) / n) + 1e-8
        adv = (adv - mean) / std
        pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv)
        value = mlp_apply(params["critic"], mb["obs"])[:, 0]
        vf = 0.5 * (value - mb["ret"]) ** 2
        loss = jnp.sum(w * (pg + cfg.vf_coef * vf - cfg.ent_coef * ent)) / n
        return loss, (jnp.sum(w * pg) / n, jnp.sum(w * vf) / n, jnp.sum(w * ent) / n)

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def update(runner, traj, adv, ret):
        n = t_len * b * a
        data = {k: v.reshape((n,) + v.shape[2:]) for k, v in traj.items()}
        data["adv"] = adv.reshape(n)
        data["ret"] = ret.reshape(n)
        mb_size = n // cfg.minibatches

        def epoch(carry, key):
            params, opt = carry
            perm = jax.random.permutation(key, n)[: mb_size * cfg.minibatches].reshape(cfg.minibatches, mb_size)

            def minibatch(carry, idx):
                params, opt = carry
                mb = jax.tree.map(lambda x: x[idx], data)
                (loss, aux), grads = grad_fn(params, mb)
                grads = clip_by_global_norm(grads, cfg.max_grad_norm)
                params, opt = adam_update(grads, opt, params, cfg.lr)
                return (params, opt), (loss, *aux)

            return jax.lax.scan(minibatch, (params, opt), perm)

        key, k_ep = jax.random.split(runner["key"])
        (params, opt), losses = jax.lax.scan(epoch, (runner["params"], runner["opt"]), jax.random.split(k_ep, cfg.epochs))
        return dict(runner, params=params, opt=opt, key=key), jax.tree.map(jnp.mean, losses)

    def iteration(runner):
        runner, traj, last_value, ret_sum, count = rollout(runner)
        adv, ret = gae(traj, last_value)
        runner, (loss, pg, vf, ent) = update(runner, traj, adv, ret)
        metrics = {
            "episode_return": ret_sum / jnp.maximum(count, 1),
            "episodes": count,
            "reward_per_step": jnp.sum(traj["rew"] * traj["valid"]) / jnp.maximum(jnp.sum(traj["valid"]), 1) / cfg.reward_scale,
            "loss": loss,
            "value_loss": vf,
            "entropy": ent,
        }
        return runner, metrics

    return jax.jit(iteration)


def init_runner(env: FormationEnv, cfg: PPOConfig) -> dict:
    key = jax.random.PRNGKey(cfg.seed)
    k_params, k_env, key = jax.random.split(key, 3)
    params = init_params(k_params, env.obs_size, env.config.action_mode, int(np.prod(env.action_shape)) or 1, cfg)
    obs, state = jax.jit(jax.vmap(AutoReset(env).reset))(jax.random.split(k_env, cfg.n_envs))
    return {"params": params, "opt": adam_init(params), "obs": obs, "state": state, "key": key}


def train(env: FormationEnv, cfg: PPOConfig = PPOConfig(), *, log: Callable[[int, dict], None] | None = None):
    """Train; returns ``(params, history)`` with ``history`` a dict of per-iteration
    NumPy arrays (``episode_return`` is the mean return of the episodes that
    ended in the iteration, NaN if none; ``env_steps`` cumulative)."""
    iteration = make_iteration(env, cfg)
    runner = init_runner(env, cfg)
    history: dict[str, list] = {}
    t0 = time.perf_counter()
    for i in range(cfg.iterations):
        runner, m = iteration(runner)
        m = {k: float(v) for k, v in jax.device_get(m).items()}
        if m["episodes"] == 0:
            m["episode_return"] = float("nan")
        m["env_steps"] = (i + 1) * cfg.n_envs * cfg.n_steps
        m["wall_s"] = time.perf_counter() - t0
        for k, v in m.items():
            history.setdefault(k, []).append(v)
        if log is not None:
            log(i, m)
    return runner["params"], {k: np.asarray(v) for k, v in history.items()}


def make_evaluator(env: FormationEnv, *, n_episodes: int = 32) -> Callable:
    """A jitted ``evaluate(actor, random, key) -> (n_episodes,)`` episode returns
    (mean over agents) of the greedy ``actor`` or, where ``random`` is True,
    of the uniformly random policy of the action space. One compile serves
    both (the same ``key`` gives both the same episodes' dispersions).

    Episodes run ``env.max_steps`` steps without auto-reset (a finished
    episode earns nothing more).
    """
    a = env.n_agents
    mode = env.config.action_mode
    discrete = mode == "motion"

    def random_action(key):
        if discrete:
            return jax.random.randint(key, (a,), 0, N_MOTIONS)
        lo = -1.0 if mode == "wrench" else 0.0
        return jax.random.uniform(key, (a,) + env.action_shape, minval=lo, maxval=1.0)

    def episode(actor, random, key):
        k0, key = jax.random.split(key)
        obs, state = env.reset(k0)

        def body(carry, k):
            obs, state = carry
            k_a, k_s = jax.random.split(k)
            rand = random_action(k_a)
            act = jnp.where(random, rand, greedy_action(actor, obs, discrete).astype(rand.dtype))
            obs, state, *_ = env.step(k_s, state, act)
            return (obs, state), None

        (obs, state), _ = jax.lax.scan(body, (obs, state), jax.random.split(key, env.max_steps))
        return jnp.mean(state.episode_return)

    def evaluate(actor, random, key):
        return jax.vmap(episode, in_axes=(None, None, 0))(actor, random, jax.random.split(key, n_episodes))

    return jax.jit(evaluate)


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
