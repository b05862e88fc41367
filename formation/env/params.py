"""Traced environment parameters, gymnax-style: what a sweep may change without
recompiling, passed to ``reset``/``step`` as a pytree of arrays (``docs/env.md``,
"Env parameters").

Promises:

* :class:`EnvParams` holds only arrays (every field a leaf), so ``jax.jit`` of
  ``env.reset(key, params)`` / ``env.step(key, state, actions, params)`` compiles
  once for every value, and ``jax.vmap`` maps over a batch of them.
* :func:`default_params` of an env is its static :class:`~formation.env.EnvConfig`
  and scenario as arrays: passing it (or ``None``) flies exactly as before.
* :func:`as_params` turns ``None``, a dict of changes or an ``EnvParams``
  into the kernels' ``EnvParams`` (the env's dtype; scalar leaves, or one per
  environment for a batched kernel), with a ``ValueError`` naming a bad leaf;
  :func:`host_params` does the same on the host (NumPy scalar leaves, equal values).
* :func:`sample_run` is :func:`formation.scenario.sample` with the dispersion
  and noise scales applied: at scale 1 every draw is bit-identical to
  ``sample``'s (the scale enters as ``v + (s - 1) (v - nominal)``); a scaled
  value is clipped into the file's support, so it stays a value the scenario
  validated.
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
from jax.tree_util import keystr, tree_leaves_with_path

from formation.env.config import EnvConfig, RewardConfig
from formation.pytree import pytree_dataclass
from formation.scenario import Scenario, dispersed_fields
from formation.scenario.sample import draw_values, initial_states, world_params
from formation.world import initial_world_state

#: Dispersed fields that are the run's initial conditions (scaled by ``initial_dispersion``).
INITIAL_FIELD = re.compile(r"^agents\[\d+\]\.(position_m\[\d\]|heading_deg|velocity_m_s\[\d\]|yaw_rate_deg_s|pressure_bar)$")
#: Dispersed fields of the model (scaled by ``model_dispersion``): the sliders'
#: mass properties and thrusters, the table's tilt. Not the tilt's azimuth (an
#: angle all round) nor fault fields (choices of a thruster, onset times).
MODEL_FIELD = re.compile(
    r"^(agents\[\d+\]\.(mass_kg|inertia_kg_m2|thrust_scale\[\d+\]|misalignment_deg\[\d+\]|com_offset_mm\[\d\])|table\.tilt_mrad)$"
)
#: Sensing noise stds of :class:`formation.world.SensingParams` (scaled by ``sensing_noise``).
SENSING_STDS = (
    "neighbour_position_std_m",
    "neighbour_heading_std_rad",
    "neighbour_velocity_std_m_s",
    "position_std_m",
    "heading_std_rad",
    "velocity_std_m_s",
    "yaw_rate_std_rad_s",
    "pressure_std_bar",
)


@pytree_dataclass
class RewardWeights:
    """The reward's weights as scalar arrays (the fields of
    :class:`~formation.env.RewardConfig`, same meaning and units)."""

    task: jnp.ndarray
    progress: jnp.ndarray
    success_bonus: jnp.ndarray
    failure_penalty: jnp.ndarray
    agent_failure_penalty: jnp.ndarray
    air_cost_per_g: jnp.ndarray
    contact_cost: jnp.ndarray
    edge_cost: jnp.ndarray
    impact_cost_per_m_s: jnp.ndarray


@pytree_dataclass
class EnvParams:
    """What a sweep may vary without recompiling (every field a scalar array).

    Attributes:
        reward: the reward's weights.
        initial_dispersion: scale of every dispersed initial condition about
            its nominal value (position, heading, velocity, yaw rate, tank
            pressure): 1 = the file's dispersion, 0 = every run starts nominal.
        model_dispersion: the same for the model's dispersed parameters
            (mass, inertia, thrust scale, misalignment, CoM offset, table tilt).
        sensing_noise: factor on every sensing noise std (1 = the file's).
        thrust_noise: factor on the thrust-magnitude noise std (1 = the file's).
    """

    reward: RewardWeights
    initial_dispersion: jnp.ndarray
    model_dispersion: jnp.ndarray
    sensing_noise: jnp.ndarray
    thrust_noise: jnp.ndarray


def reward_weights(reward: RewardConfig, dtype=jnp.float32, asarray=jnp.asarray) -> RewardWeights:
    """:class:`RewardWeights` of a static :class:`RewardConfig` (``asarray``:
    ``jnp.asarray``, or ``np.asarray`` for host leaves)."""
    return RewardWeights(**{f.name: asarray(getattr(reward, f.name), dtype) for f in dataclasses.fields(RewardConfig)})


def default_params(config: EnvConfig = EnvConfig(), **changes) -> EnvParams:
    """The parameters that fly as the static configuration says (scales 1),
    with ``changes`` (field name -> value; reward weights by name too)."""
    return _default_params(config, changes, jnp.asarray)


def _default_params(config: EnvConfig, changes: dict, asarray) -> EnvParams:
    dtype = jnp.dtype(config.dtype)
    reward_names = {f.name for f in dataclasses.fields(RewardConfig)}
    top = {f.name for f in dataclasses.fields(EnvParams)} - {"reward"}
    bad = set(changes) - reward_names - top
    if bad:
        raise ValueError(f"unknown env parameters {sorted(bad)}; known: {sorted(top | reward_names)}")
    reward = reward_weights(config.reward, dtype, asarray)
    reward = reward.replace(**{k: asarray(v, dtype) for k, v in changes.items() if k in reward_names})
    scales = {k: asarray(changes.get(k, 1.0), dtype) for k in top}
    return EnvParams(reward=reward, **scales)


def _scale(value, dist, s):
    """``value`` moved about the distribution's nominal by the factor ``s``,
    within its support (``v + (s - 1)(v - nominal)``: exact at ``s = 1``)."""
    lo, hi = dist.support
    out = value + (s - 1.0) * (value - dist.nominal)
    return jnp.clip(out, lo, hi).astype(value.dtype)


def sample_run(scenario: Scenario, key, params: EnvParams, *, dtype=jnp.float32):
    """``(world_params, world_state)`` of one dispersed run under ``params``
    (:func:`formation.scenario.sample` with the scales of :class:`EnvParams`)."""
    values = draw_values(scenario, key, dtype)
    for path, dist in dispersed_fields(scenario):
        if not dist.dispersed:
            continue
        if INITIAL_FIELD.match(path):
            values[path] = _scale(values[path], dist, jnp.asarray(params.initial_dispersion, dtype))
        elif MODEL_FIELD.match(path):
            values[path] = _scale(values[path], dist, jnp.asarray(params.model_dispersion, dtype))
    wp = world_params(scenario, values, dtype)
    sensing = wp.sensing.replace(**{k: getattr(wp.sensing, k) * jnp.asarray(params.sensing_noise, dtype) for k in SENSING_STDS})
    disturbance = wp.disturbance.replace(thrust_noise_std=wp.disturbance.thrust_noise_std * jnp.asarray(params.thrust_noise, dtype))
    wp = wp.replace(sensing=sensing, disturbance=disturbance)
    states, pressures = initial_states(scenario, values, dtype)
    return wp, initial_world_state(wp, states, pressures)


def as_params(config: EnvConfig, params, n_envs: int | None = None) -> EnvParams:
    """``params`` as the :class:`EnvParams` a compiled kernel takes: ``None``
    (the defaults of ``config``), a dict of changes to the defaults (field
    names, reward weights by name too) or an ``EnvParams``; cast to the env's
    dtype. With ``n_envs`` every leaf comes back with a leading axis of
    ``n_envs`` (a scalar leaf is shared by every environment, an ``(n_envs,)``
    one is per environment), so the kernel's traced signature never changes;
    without it every leaf must be a scalar."""
    params = _checked(config, params, n_envs, jnp.asarray)
    dtype = jnp.dtype(config.dtype)
    shape = () if n_envs is None else (n_envs,)
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x, dtype), shape), params)


def host_params(config: EnvConfig, params) -> EnvParams:
    """:func:`as_params` without ``n_envs``, on the host: the same checks and
    values, every leaf a NumPy scalar of the dtype JAX would give it. No
    device op runs (the PettingZoo adapter's constructor: an eager JAX op
    compiles a small program the first time, about 0.05-0.1 s each)."""
    params = _checked(config, params, None, np.asarray)
    dtype = jax.dtypes.canonicalize_dtype(jnp.dtype(config.dtype))
    return jax.tree.map(lambda x: np.asarray(x).astype(dtype, copy=False), params)


def _checked(config: EnvConfig, params, n_envs: int | None, asarray) -> EnvParams:
    """``params`` (``None``, a dict of changes or an ``EnvParams``) as an
    ``EnvParams`` (defaults' leaves made with ``asarray``), every leaf's shape checked."""
    if params is None:
        params = _default_params(config, {}, asarray)
    elif isinstance(params, dict):
        params = _default_params(config, params, asarray)
    elif not isinstance(params, EnvParams):
        raise TypeError(f"params must be None, a dict of changes or an EnvParams, got {type(params).__name__}")
    allowed = [()] if n_envs is None else [(), (n_envs,)]
    for path, leaf in tree_leaves_with_path(params):
        if jnp.shape(leaf) not in allowed:
            want = "a scalar" if n_envs is None else f"a scalar or of shape ({n_envs},) (one per environment)"
            raise ValueError(f"params{keystr(path)} must be {want}, got shape {jnp.shape(leaf)}")
    return params
