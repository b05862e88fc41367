"""The policy record, its gains, and helpers shared by the controllers.

A policy is a :class:`Policy` record registered by name in
:data:`formation.controllers.POLICIES`. It is written for **one agent** and ``vmap``-ed over
agents and environments by the caller:

    act(gains, obs, ctx) -> wrench (3,)   body [f_x (N), f_y (N), tau (N m)]
                          -> motion ()    int index into MOTION_NAMES (6 = none)

``obs`` is one agent's slice of :class:`formation.world.Observation` (the world's
noisy sensing: own pose/velocity, neighbour slots in the body frame) and ``ctx``
its :class:`formation.tasks.PolicyContext` (what the current phase asks).
``gains`` is a dict of arrays made by ``prepare`` from the validated file
values, so gains are traced leaves (they could be dispersed in Monte Carlo).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import jax.numpy as jnp

from formation.params import PAPER_INERTIA_KG_M2, PAPER_MASS_KG


@dataclasses.dataclass(frozen=True)
class Gain:
    """One gain: default, bounds and meaning (units in the name)."""

    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    length: int | None = None  # arrays: exact length
    choices: tuple[str, ...] | None = None  # strings (or arrays of strings): allowed values


@dataclasses.dataclass(frozen=True)
class Policy:
    """A registered controller.

    Attributes:
        name: registry name.
        output: ``"wrench"`` (body wrench through the allocator) or
            ``"motion"`` (directed motions, RC mode).
        summary: one line.
        gains: gain name -> :class:`Gain`.
        act: ``act(gains, obs, ctx)`` for one agent.
        prepare: ``prepare(gains: dict of Python values, info: dict) -> dict of
            arrays`` (default: every value to an array). ``info`` holds
            ``control_dt_s``, ``n_steps`` and ``dtype``.
        validate: optional ``validate(where, gains)`` for checks across gains
            (raise with ``where.key(name).fail(value, message)``).
        init: stateful controllers only: ``init(gains, n_agents, dtype)`` -> one
            agent's controller state (a pytree: a filter, an integrator), carried
            by the rollout from step to step.
        step: stateful controllers only: ``step(gains, obs, ctx, state) ->
            (output, state)``; ``act`` is then ``step`` from a fresh ``init``.
            Their gains carry ``control_dt_s`` (added by :meth:`arrays`).
    """

    name: str
    output: str
    summary: str
    gains: dict[str, Gain]
    act: Callable[..., Any]
    prepare: Callable[[dict, dict], dict] | None = None
    validate: Callable[..., None] | None = None
    init: Callable[..., Any] | None = None
    step: Callable[..., Any] | None = None

    @property
    def stateful(self) -> bool:
        return self.step is not None

    def arrays(self, gains: dict, info: dict) -> dict:
        if self.prepare is not None:
            out = self.prepare(gains, info)
        else:
            out = {k: jnp.asarray(v, info["dtype"]) for k, v in gains.items()}
        if self.stateful:
            out = {**out, "control_dt_s": jnp.asarray(info["control_dt_s"], info["dtype"])}
        return out


# --- nominal design model: what a controller assumes (not the dispersed truth)

NOMINAL_MASS_KG = PAPER_MASS_KG
NOMINAL_INERTIA_KG_M2 = PAPER_INERTIA_KG_M2


def common_limits() -> dict[str, Gain]:
    """Gains every wrench controller has: saturation and its design model."""
    return {
        "max_force_n": Gain(0.8, "largest commanded force magnitude, N (two thrusters give 1.4 N)", lo=0.0, lo_open=True),
        "max_torque_n_m": Gain(0.25, "largest commanded torque, N m (four thrusters give 0.39 N m)", lo=0.0, lo_open=True),
        "mass_kg": Gain(NOMINAL_MASS_KG, "design-model mass, kg (the paper's)", lo=0.0, lo_open=True),
        "inertia_kg_m2": Gain(NOMINAL_INERTIA_KG_M2, "design-model yaw inertia, kg m^2 (the paper's)", lo=0.0, lo_open=True),
    }


def wrap(angle):
    """Wrap an angle to ``[-pi, pi)``."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def rot(theta):
    """``(2, 2)`` rotation matrix body -> inertial."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])


def to_body(theta, v_inertial):
    """Body components of an inertial vector ``(2,)``."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack([c * v_inertial[0] + s * v_inertial[1], -s * v_inertial[0] + c * v_inertial[1]])


def to_inertial(theta, v_body):
    """Inertial components of a body vector ``(2,)``."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack([c * v_body[0] - s * v_body[1], s * v_body[0] + c * v_body[1]])


def clip_norm(v, limit):
    """Scale ``v`` down to norm ``limit`` if it is longer (smooth at 0)."""
    n = jnp.sqrt(jnp.sum(v * v) + 1e-12)
    return v * jnp.minimum(1.0, limit / n)


def saturate_wrench(gains, force_body, torque):
    """``(3,)`` body wrench with force and torque clipped to the gain limits."""
    f = clip_norm(force_body, gains["max_force_n"])
    t = jnp.clip(torque, -gains["max_torque_n_m"], gains["max_torque_n_m"])
    return jnp.concatenate([f, t[None]])


def attitude_torque(gains, theta, r, theta_ref, r_ref, alpha_ref, omega, zeta, max_rate):
    """PD heading loop (cascade with a yaw-rate limit), N m, before saturation.

    ``alpha = alpha_ref - 2 zeta omega (r - r_ref - sat(-omega/(2 zeta) e))`` with
    ``e = wrap(theta - theta_ref)``: the linear PD for small errors, a yaw rate of at
    most ``max_rate`` on the way for large ones.
    """
    kv = 2.0 * zeta * omega
    e = wrap(theta - theta_ref)
    r_des = r_ref + jnp.clip(-(omega * omega / kv) * e, -max_rate, max_rate)
    alpha = alpha_ref + kv * (r_des - r)
    return gains["inertia_kg_m2"] * alpha


def tracking_accel(e, e_dot, a_ref, kp, kv, max_speed):
    """Cascade PD on a double integrator: ``a = a_ref - kv (e_dot + sat((kp/kv) e))``.

    The same as ``a_ref - kp e - kv e_dot`` while ``|(kp/kv) e| <= max_speed``;
    beyond that the closing speed is limited to ``max_speed`` (m/s).
    """
    v_corr = clip_norm((kp / kv) * e, max_speed)
    return a_ref - kv * (e_dot + v_corr)


def neighbour_mask_of(obs, index):
    """``(K,)`` bool: the slots that hold agent ``index``."""
    return obs.neighbour_mask & (obs.neighbour_index == index)
