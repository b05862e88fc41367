"""Finite bounds of the observation vector and the global state (``docs/env.md``,
"Observation bounds" and "Global state").

Promises (``A`` agents, ``K`` neighbour slots, ``D`` observation length):

* :func:`observation_bounds` gives ``(low, high)``, ``(D,)`` float32, one natural
  bound per element of :func:`formation.controllers.observe.element_names`:
  cos/sin and the table-normalized position in ``[-1, 1]``, flags and masks,
  pressure and progress in ``[0, 1]``, metric offsets within the nominal
  table's diagonal, scaled velocities within :data:`RATE_BOUND`.
* :func:`clip_observation` clips an ``(A, D)`` observation into them; the
  functional env applies it, so the adapter's arrays are the same.
* :func:`state_vector` is the global state (ground truth, table frame) of an
  :class:`~formation.env.EnvState`, ``(S,)`` with ``S = A * STATE_AGENT_SIZE +
  STATE_GLOBAL_SIZE``, clipped into :func:`state_bounds`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from formation.controllers import observe
from formation.dynamics import body_velocity

#: Re-exported from :mod:`formation.controllers.observe`, where the
#: observation's bounds live beside its elements (the ``trained`` controllers clip too).
RATE_BOUND = observe.RATE_BOUND
_bound = observe.bound


def table_diagonal_m(scenario) -> float:
    """The nominal table's diagonal, m: the bound of every metric offset."""
    return observe.table_diagonal_m(scenario.table.size_m)


def observation_bounds(scenario, n_slots: int) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 ``(D,)`` of the observation vector
    (:func:`formation.controllers.observe.observation_bounds` on the nominal table)."""
    return observe.observation_bounds(n_slots, scenario.table.size_m)


def clip_observation(obs, scenario, n_slots: int):
    """``obs (A, D)`` clipped into :func:`observation_bounds` (same dtype)."""
    return observe.clip(obs, scenario.table.size_m)


#: (name, meaning) of one agent's block of the global state (ground truth, table frame).
STATE_AGENT_ELEMENTS = (
    ("x", "x / (table_x / 2) - 1, in [-1, 1]"),
    ("y", "y / (table_y / 2) - 1"),
    ("cos_theta", "cos of the heading"),
    ("sin_theta", "sin of the heading"),
    ("v_x", "table-frame velocity along X / 0.5 m/s, in [-5, 5]"),
    ("v_y", "table-frame velocity along Y / 0.5 m/s"),
    ("r", "yaw rate / 0.5 rad/s, in [-5, 5]"),
    ("pressure", "tank pressure / 200 bar, in [0, 1]"),
    ("grounded", "1 if grounded"),
    ("lost", "1 if lost off a drop edge"),
    ("done", "1 if terminated or truncated"),
    ("ref_x", "reference position last shown, x / (table_x / 2) - 1"),
    ("ref_y", "the same along y"),
)
#: (name, meaning) of the global block, after the agents' blocks.
STATE_GLOBAL_ELEMENTS = (
    ("episode_progress", "control steps / max_steps, in [0, 1]"),
    ("phase_progress", "phase index / number of phases (1 when finished), in [0, 1]"),
)
STATE_AGENT_SIZE = len(STATE_AGENT_ELEMENTS)
STATE_GLOBAL_SIZE = len(STATE_GLOBAL_ELEMENTS)
_STATE_AGENT_KINDS = ("unit",) * 4 + ("rate",) * 3 + ("fraction",) * 4 + ("unit",) * 2


def state_size(n_agents: int) -> int:
    return n_agents * STATE_AGENT_SIZE + STATE_GLOBAL_SIZE


def state_names(agent_names) -> tuple[str, ...]:
    """Names of the state elements, in order (``<agent>_<name>``, then the global block)."""
    return tuple(f"{a}_{n}" for a in agent_names for n, _ in STATE_AGENT_ELEMENTS) + tuple(n for n, _ in STATE_GLOBAL_ELEMENTS)


def state_bounds(n_agents: int) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 ``(S,)`` of :func:`state_vector`."""
    pairs = [_bound(k, 0.0) for k in _STATE_AGENT_KINDS] * n_agents + [(0.0, 1.0)] * STATE_GLOBAL_SIZE
    low, high = np.array(pairs, np.float32).T
    return low, high


def state_vector(state, max_steps: int, n_phases: int, dtype=jnp.float32):
    """The global state ``(S,)`` of an ``EnvState`` (ground truth: no sensor noise)."""
    ws = state.world
    s6 = ws.sliders.state.astype(dtype)
    half = 0.5 * jnp.asarray(state.world_params.table.size_m, dtype)
    th = s6[:, 2]
    v_table = body_velocity(-th, s6[:, 3:5])  # body -> table frame: rotate by +theta
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    per_agent = jnp.stack(
        [
            s6[:, 0] / half[0] - 1.0,
            s6[:, 1] / half[1] - 1.0,
            jnp.cos(th),
            jnp.sin(th),
            v_table[:, 0] / observe.VELOCITY_SCALE_M_S,
            v_table[:, 1] / observe.VELOCITY_SCALE_M_S,
            s6[:, 5] / observe.YAW_RATE_SCALE_RAD_S,
            f(ws.sliders.air.pressure_bar) / observe.PRESSURE_SCALE_BAR,
            f(ws.sliders.grounded),
            f(ws.lost),
            f(state.done),
            f(state.ref_position_m[:, 0]) / half[0] - 1.0,
            f(state.ref_position_m[:, 1]) / half[1] - 1.0,
        ],
        axis=-1,
    )
    glob = jnp.stack([f(state.step) / max_steps, f(state.timeline.phase) / max(n_phases, 1)])
    out = jnp.concatenate([per_agent.reshape(-1), glob])
    low, high = state_bounds(per_agent.shape[0])
    return jnp.clip(out, jnp.asarray(low, dtype), jnp.asarray(high, dtype))
