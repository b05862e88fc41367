"""The flat per-agent observation vector, element by element (``docs/env.md``).

Promises (``A`` agents, ``K`` neighbour slots):

* :func:`flatten` turns the world's noisy :class:`formation.world.Observation`
  and the current phase's :class:`formation.tasks.PolicyContext` into an
  ``(A, D)`` array with ``D = OWN_SIZE + TASK_SIZE + K * SLOT_SIZE``, laid out
  as :func:`element_names` lists (the same order; ``docs/env.md`` shows the
  table).
* Every element is a fixed, documented function of those two objects: scales
  are constants, never statistics of the data. Task terms are computed from
  the agent's *noisy* own pose (what it would know on the table).
* A terminated agent's row is all zero.
* :func:`observation_bounds` gives each element's natural, finite bound
  (``docs/env.md``, "Observation bounds") and :func:`clip` clips into them;
  the env and the ``trained`` controllers both clip, so a policy sees on the
  table exactly what it saw in training.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from formation.dynamics import body_velocity
from formation.world import Observation, wrap_angle

#: Velocity scale, m/s: observed velocities are divided by it.
VELOCITY_SCALE_M_S = 0.5
#: Yaw-rate scale, rad/s.
YAW_RATE_SCALE_RAD_S = 0.5
#: Pressure scale, bar: the paper's trial fill.
PRESSURE_SCALE_BAR = 200.0

#: (name, meaning) of the own-state block.
OWN_ELEMENTS = (
    ("own_x", "x / (table_x / 2) - 1: own position along X, noisy, -1..1 on the table"),
    ("own_y", "y / (table_y / 2) - 1"),
    ("own_cos_theta", "cos(theta), noisy own heading"),
    ("own_sin_theta", "sin(theta)"),
    ("own_v_x", "body-frame v_x / 0.5 m/s, noisy"),
    ("own_v_y", "body-frame v_y / 0.5 m/s"),
    ("own_r", "yaw rate / 0.5 rad/s"),
    ("own_pressure", "tank pressure / 200 bar, noisy"),
    ("own_grounded", "1 if grounded (exact)"),
)
#: (name, meaning) of the task block (the current phase's reference for the agent).
TASK_ELEMENTS = (
    ("task_active", "1 if the agent takes part in the current phase"),
    ("goal_dx", "reference position minus own, body X_B, m"),
    ("goal_dy", "reference position minus own, body Y_B, m"),
    ("goal_cos_dtheta", "cos(theta_ref - theta)"),
    ("goal_sin_dtheta", "sin(theta_ref - theta)"),
    ("goal_v_x", "reference velocity minus own, body X_B, / 0.5 m/s"),
    ("goal_v_y", "reference velocity minus own, body Y_B, / 0.5 m/s"),
    ("goal_r", "reference yaw rate minus own / 0.5 rad/s"),
    ("has_partner", "1 if the phase names a docking partner"),
    ("port_cos", "cos of own docking-port angle from X_B"),
    ("port_sin", "sin of own docking-port angle"),
    ("partner_port_cos", "cos of the partner's port angle (its body frame)"),
    ("partner_port_sin", "sin of the partner's port angle"),
    ("phase_progress", "phase time / episode duration, 0..1"),
)
#: (name, meaning) of one neighbour slot (repeated ``K`` times, nearest first).
SLOT_ELEMENTS = (
    ("mask", "1 if the slot holds a detection (else the slot is all zero)"),
    ("dx", "neighbour position relative to own, body X_B, m, noisy"),
    ("dy", "body Y_B, m"),
    ("cos_dtheta", "cos of relative heading"),
    ("sin_dtheta", "sin of relative heading"),
    ("dv_x", "relative velocity, body X_B, / 0.5 m/s, noisy"),
    ("dv_y", "body Y_B, / 0.5 m/s"),
)
OWN_SIZE = len(OWN_ELEMENTS)
TASK_SIZE = len(TASK_ELEMENTS)
SLOT_SIZE = len(SLOT_ELEMENTS)


def obs_size(n_slots: int) -> int:
    """``D``, the length of one agent's observation."""
    return OWN_SIZE + TASK_SIZE + n_slots * SLOT_SIZE


def element_names(n_slots: int) -> tuple[str, ...]:
    """Names of the ``D`` elements, in order (slots as ``slot{k}_{name}``)."""
    names = [n for n, _ in OWN_ELEMENTS] + [n for n, _ in TASK_ELEMENTS]
    for k in range(n_slots):
        names += [f"slot{k}_{n}" for n, _ in SLOT_ELEMENTS]
    return tuple(names)


def flatten(obs: Observation, ctx, table_size_m, duration_s: float, done) -> jnp.ndarray:
    """``(A, D)`` observation vectors.

    Args:
        obs: the world's sensing of one environment.
        ctx: :class:`formation.tasks.PolicyContext` with leaves over agents.
        table_size_m: ``(2,)`` table extent, m.
        duration_s: the episode's duration, s (scales ``phase_progress``).
        done: ``(A,)`` bool, terminated agents (their rows are zeroed).

    Returns:
        ``(A, D)`` array in the dtype of ``obs.pose``.
    """
    dtype = obs.pose.dtype
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    half = 0.5 * jnp.asarray(table_size_m, dtype)
    x, y, th = obs.pose[:, 0], obs.pose[:, 1], obs.pose[:, 2]
    own = jnp.stack(
        [
            x / half[0] - 1.0,
            y / half[1] - 1.0,
            jnp.cos(th),
            jnp.sin(th),
            obs.velocity[:, 0] / VELOCITY_SCALE_M_S,
            obs.velocity[:, 1] / VELOCITY_SCALE_M_S,
            obs.velocity[:, 2] / YAW_RATE_SCALE_RAD_S,
            obs.pressure_bar / PRESSURE_SCALE_BAR,
            f(obs.grounded),
        ],
        axis=-1,
    )

    active = jnp.asarray(ctx.active, bool)
    ref = jnp.asarray(ctx.ref_pose, dtype)
    ref_v = jnp.asarray(ctx.ref_velocity, dtype)
    d_pos = body_velocity(th, ref[:, :2] - obs.pose[:, :2])
    d_th = wrap_angle(ref[:, 2] - th)
    # Reference velocity (inertial) into the body frame, minus own body velocity.
    d_vel = body_velocity(th, ref_v[:, :2]) - obs.velocity[:, :2]
    d_r = ref_v[:, 2] - obs.velocity[:, 2]
    has_partner = jnp.asarray(ctx.partner) >= 0
    port = jnp.asarray(ctx.port_angle_rad, dtype)
    pport = jnp.asarray(ctx.partner_port_angle_rad, dtype)
    progress = jnp.clip(jnp.asarray(ctx.phase_time_s, dtype) / duration_s, 0.0, 1.0)
    a = active.astype(dtype)
    task = jnp.stack(
        [
            a,
            a * d_pos[:, 0],
            a * d_pos[:, 1],
            jnp.where(active, jnp.cos(d_th), 1.0),
            a * jnp.sin(d_th),
            a * d_vel[:, 0] / VELOCITY_SCALE_M_S,
            a * d_vel[:, 1] / VELOCITY_SCALE_M_S,
            a * d_r / YAW_RATE_SCALE_RAD_S,
            f(has_partner),
            jnp.where(has_partner, jnp.cos(port), 0.0),
            jnp.where(has_partner, jnp.sin(port), 0.0),
            jnp.where(has_partner, jnp.cos(pport), 0.0),
            jnp.where(has_partner, jnp.sin(pport), 0.0),
            progress,
        ],
        axis=-1,
    )

    m = obs.neighbour_mask
    mf = f(m)
    h = obs.neighbour_heading_rad
    slots = jnp.stack(
        [
            mf,
            obs.neighbour_position_m[..., 0],
            obs.neighbour_position_m[..., 1],
            jnp.where(m, jnp.cos(h), 0.0),
            jnp.where(m, jnp.sin(h), 0.0),
            obs.neighbour_velocity_m_s[..., 0] / VELOCITY_SCALE_M_S,
            obs.neighbour_velocity_m_s[..., 1] / VELOCITY_SCALE_M_S,
        ],
        axis=-1,
    )  # (A, K, SLOT_SIZE)
    n_agents = own.shape[0]
    out = jnp.concatenate([own, task, slots.reshape(n_agents, -1)], axis=-1)
    return jnp.where(done[:, None], 0.0, out).astype(dtype)


#: Bound of every scaled velocity / yaw-rate element (in units of
#: :data:`VELOCITY_SCALE_M_S` / :data:`YAW_RATE_SCALE_RAD_S`): 5 x 0.5 = 2.5 m/s
#: and 2.5 rad/s. The paper's Slider (0.7 N thrusters, ~10 kg) crosses a 4 m table
#: well below that; faster values are clipped.
RATE_BOUND = 5.0

#: Element name -> kind of bound (:func:`bound`); slot elements by their slot name.
BOUND_KIND = {
    "own_x": "unit",
    "own_y": "unit",
    "own_cos_theta": "unit",
    "own_sin_theta": "unit",
    "own_v_x": "rate",
    "own_v_y": "rate",
    "own_r": "rate",
    "own_pressure": "fraction",
    "own_grounded": "fraction",
    "task_active": "fraction",
    "goal_dx": "metric",
    "goal_dy": "metric",
    "goal_cos_dtheta": "unit",
    "goal_sin_dtheta": "unit",
    "goal_v_x": "rate",
    "goal_v_y": "rate",
    "goal_r": "rate",
    "has_partner": "fraction",
    "port_cos": "unit",
    "port_sin": "unit",
    "partner_port_cos": "unit",
    "partner_port_sin": "unit",
    "phase_progress": "fraction",
    "mask": "fraction",
    "dx": "metric",
    "dy": "metric",
    "cos_dtheta": "unit",
    "sin_dtheta": "unit",
    "dv_x": "rate",
    "dv_y": "rate",
}


def table_diagonal_m(table_size_m) -> float:
    """The (nominal) table's diagonal, m: the bound of every metric offset."""
    x, y = (float(v) for v in np.asarray(table_size_m).reshape(2))
    return float(math.hypot(x, y))


def bound(kind: str, diag_m: float) -> tuple[float, float]:
    """``(low, high)`` of one kind of element: ``unit`` [-1, 1], ``fraction``
    [0, 1], ``rate`` +-:data:`RATE_BOUND`, ``metric`` +-``diag_m``."""
    return {
        "unit": (-1.0, 1.0),
        "fraction": (0.0, 1.0),
        "rate": (-RATE_BOUND, RATE_BOUND),
        "metric": (-diag_m, diag_m),
    }[kind]


def observation_bounds(n_slots: int, table_size_m) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 ``(D,)`` of the observation vector on a table of
    nominal size ``table_size_m`` (m; static, not a dispersed draw)."""
    diag = table_diagonal_m(table_size_m)
    names = element_names(n_slots)
    pairs = [bound(BOUND_KIND[n.split("_", 1)[1] if n.startswith("slot") else n], diag) for n in names]
    low, high = np.array(pairs, np.float32).T
    return low, high


def clip(obs, table_size_m):
    """``obs (..., D)`` clipped into :func:`observation_bounds` (same dtype).

    ``table_size_m`` is the nominal table (a tuple, or an array: traceable,
    as the ``trained`` controllers' gains carry it)."""
    n_slots = (obs.shape[-1] - OWN_SIZE - TASK_SIZE) // SLOT_SIZE
    names = element_names(n_slots)
    kinds = [BOUND_KIND[n.split("_", 1)[1] if n.startswith("slot") else n] for n in names]
    metric = np.array([k == "metric" for k in kinds])
    low, high = np.array([bound(k, 0.0) for k in kinds], np.float32).T  # metric rows filled below
    size = jnp.asarray(table_size_m, obs.dtype)
    diag = jnp.sqrt(jnp.sum(size * size))
    low = jnp.where(metric, -diag, jnp.asarray(low, obs.dtype))
    high = jnp.where(metric, diag, jnp.asarray(high, obs.dtype))
    return jnp.clip(obs, low, high)
