"""Helpers shared by the controller tests: a policy's gains as arrays, one
agent's observation and its policy context (float64), built the same way for
every test of ``tests/controllers/``."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from formation.controllers import POLICIES
from formation.tasks.base import PolicyContext
from formation.world import Observation

#: Agents in the scenario of the default context, and neighbours each agent sees.
A, K = 3, 2
#: The control step the gains are built for, s (the bundled scenarios' 0.5 s).
CONTROL_DT_S = 0.5


def gains(name, **over):
    """``name``'s default gains with ``over`` changed, as the arrays its ``act`` takes."""
    p = POLICIES[name]
    g = {k: v.default for k, v in p.gains.items()}
    g.update(over)
    return p.arrays(g, {"dtype": jnp.float64, "n_steps": 100, "control_dt_s": CONTROL_DT_S})


def observation(pose, vel=None, rho=None, nu=None, dpsi=None, index=None, mask=None):
    """One agent's observation; its neighbour slots are as many as ``index`` has
    entries (``K`` when it is not given), empty unless given."""
    k = K if index is None else len(index)
    return Observation(
        neighbour_position_m=jnp.zeros((k, 2)) if rho is None else jnp.asarray(rho, jnp.float64),
        neighbour_heading_rad=jnp.zeros((k,)) if dpsi is None else jnp.asarray(dpsi, jnp.float64),
        neighbour_velocity_m_s=jnp.zeros((k, 2)) if nu is None else jnp.asarray(nu, jnp.float64),
        neighbour_mask=jnp.zeros((k,), bool) if mask is None else jnp.asarray(mask),
        neighbour_index=jnp.full((k,), -1, jnp.int32) if index is None else jnp.asarray(index, jnp.int32),
        pose=jnp.asarray(pose, jnp.float64),
        velocity=jnp.zeros(3) if vel is None else jnp.asarray(vel, jnp.float64),
        pressure_bar=jnp.asarray(200.0),
        grounded=jnp.asarray(False),
        lost=jnp.asarray(False),
    )


def context(index=0, ref=(2.0, 2.0, 0.0), n_agents=A, partner=-1, port=0.0, pport=0.0, step=0, t=0.0):
    """Agent ``index``'s policy context: reference pose ``ref``, no formation
    offsets, no leader; ``partner`` and the two port angles for docking."""
    z = jnp.zeros(3)
    return PolicyContext(
        index=jnp.asarray(index, jnp.int32),
        active=jnp.asarray(True),
        ref_pose=jnp.asarray(ref, jnp.float64),
        ref_velocity=z,
        ref_accel=z,
        formation_offset_m=jnp.zeros((n_agents, 2)),
        formation_rate_m_s=jnp.zeros((n_agents, 2)),
        leader=jnp.asarray(-1, jnp.int32),
        partner=jnp.asarray(partner, jnp.int32),
        port_angle_rad=jnp.asarray(port, jnp.float64),
        partner_port_angle_rad=jnp.asarray(pport, jnp.float64),
        phase_time_s=jnp.asarray(t, jnp.float64),
        step=jnp.asarray(step, jnp.int32),
    )


@functools.partial(jax.jit, static_argnums=0)
def act(name, gains, obs, ctx):
    """``POLICIES[name].act`` as one compiled program per policy and shapes (an
    eager call compiles each of its operations on its own: 118 small programs,
    6 s of CPU, for the three calls of the relative-sensing test)."""
    return POLICIES[name].act(gains, obs, ctx)
