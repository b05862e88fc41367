"""The networks, action distributions and optimizer the pure-JAX PPO trainers
share (:mod:`formation.env.ippo`, :mod:`formation.env.mappo`).

Promises:

* An MLP is a list of ``{"w": (in, out), "b": (out,)}`` layers, tanh hidden
  layers and a linear output, float32 (the layout
  :mod:`formation.controllers.weights` stores and
  :mod:`formation.controllers.trained` flies).
* Continuous action modes (``wrench``, ``duty``) use a diagonal Gaussian with a
  state-independent log-std (``params["log_std"]``); ``motion`` uses a
  categorical over the seven directed motions. :func:`greedy_action` is the
  Gaussian's mean clipped to ``[-1, 1]``, or the argmax.
* Adam and global-norm clipping are written here (no optax): a few lines, and
  one less dependency.
* :class:`CountedJit` is ``jax.jit`` with a public count of its traces
  (``.traces``): each trace is one program to lower and compile, so a test
  can say "one compile served training and evaluation" without JAX's
  private cache attributes.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from formation.env.actions import N_MOTIONS


class CountedJit:
    """``jax.jit(fn)`` that counts how often JAX traces ``fn`` (``traces``).

    A trace happens for every new input signature (shapes, dtypes, static
    structure): each is one program that is lowered and compiled (or read
    from the persistent cache). Calls that reuse a compiled program do not
    trace, so ``traces`` is the number of distinct programs this function has
    made."""

    def __init__(self, fn):
        self.traces = 0

        @functools.wraps(fn)
        def traced(*args, **kwargs):
            self.traces += 1  # runs at trace time only
            return fn(*args, **kwargs)

        self._jitted = jax.jit(traced)

    def __call__(self, *args, **kwargs):
        return self._jitted(*args, **kwargs)

    def lower(self, *args, **kwargs):
        """The jitted function's ``lower`` (for ahead-of-time compiles)."""
        return self._jitted.lower(*args, **kwargs)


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


def init_params(key, obs_size: int, critic_size: int, action_mode: str, act_dim: int, hidden, init_log_std: float) -> dict:
    """Actor (on ``obs_size`` inputs), critic (on ``critic_size``) and, in the
    continuous modes, the log-std."""
    ka, kc = jax.random.split(key)
    out = N_MOTIONS if action_mode == "motion" else act_dim
    params = {
        "actor": mlp_init(ka, (obs_size, *hidden, out), last_scale=0.01),
        "critic": mlp_init(kc, (critic_size, *hidden, 1), last_scale=1.0),
    }
    if action_mode != "motion":
        params["log_std"] = jnp.full((act_dim,), init_log_std, jnp.float32)
    return params


def logp_entropy(params, obs, actions, discrete: bool):
    """Log-probability of ``actions`` and the entropy of the policy at ``obs``."""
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
    logp, _ = logp_entropy(params, obs, a, discrete)
    return a, logp


def greedy_action(actor: list[dict], obs, discrete: bool):
    """The deterministic action: the Gaussian's mean (clipped) or the argmax."""
    out = mlp_apply(actor, obs)
    return jnp.argmax(out, axis=-1) if discrete else jnp.clip(out, -1.0, 1.0)


def random_action(key, shape: tuple[int, ...], action_mode: str):
    """The uniformly random policy of the action space, ``shape`` = batch + action shape."""
    if action_mode == "motion":
        return jax.random.randint(key, shape, 0, N_MOTIONS)
    lo = -1.0 if action_mode == "wrench" else 0.0
    return jax.random.uniform(key, shape, minval=lo, maxval=1.0)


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
