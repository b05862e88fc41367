"""What one control step cost each agent in air and contact, and its price in
reward (``docs/env.md``, "Rewards": the defaults and why).

Promises:

* :func:`step_costs` reads only what the world reported (the world state
  before and after the step, and its :class:`~formation.world.StepEvents`):
  per agent ``air_used_g``, ``contacts`` (slider-slider contact impulses, the
  sweep's ``collisions`` column counts the same), ``edge_hits`` (bumper
  impulses, the sweep's ``edge_hits``) and ``impact_speed_m_s``.
* ``impact_speed_m_s`` is an upper bound of the normal closing speed of the
  step's hardest contact, from the velocities at the start of the step: the
  largest relative speed ``|v_i - v_j|`` over the partners ``j`` the agent
  touched, and the agent's own speed if it hit a bumper (the wall does not
  move). Zero without contact.
* :func:`price` is the reward's cost term of those quantities with the
  weights of :class:`~formation.env.config.RewardConfig`; it is >= 0 and is
  0 for a step without air, contact or edge.
* Jittable and ``vmap``-able, for one environment (leading agent axis ``A``).
"""

from __future__ import annotations

import jax.numpy as jnp

from formation import dynamics

#: The per-agent quantities :func:`step_costs` returns (also the ``info`` keys
#: the env reports them under, and what the trainers log per episode).
COST_KEYS = ("air_used_g", "contacts", "edge_hits", "impact_speed_m_s")


def step_costs(ws0, ws, events) -> dict:
    """Air, contact and edge quantities of one step, each ``(A,)``.

    Args:
        ws0: the world state before the step.
        ws: the world state after it.
        events: the step's :class:`~formation.world.StepEvents`.
    """
    dtype = ws.sliders.state.dtype
    v0 = dynamics.inertial_velocity(ws0.sliders.state)  # (A, 2) m/s, before the step
    rel = jnp.linalg.norm(v0[:, None, :] - v0[None, :, :], axis=-1)  # (A, A)
    pair_speed = jnp.max(jnp.where(events.collided_with, rel, 0.0), axis=-1)
    edge_speed = jnp.where(events.edge_hit, jnp.linalg.norm(v0, axis=-1), 0.0)
    return {
        "air_used_g": jnp.asarray(1000.0 * events.air_used_kg, dtype),
        "contacts": jnp.asarray(events.collision_count, dtype),
        "edge_hits": jnp.asarray(ws.edge_hit_count - ws0.edge_hit_count, dtype),
        "impact_speed_m_s": jnp.asarray(jnp.maximum(pair_speed, edge_speed), dtype),
    }


def price(w, costs: dict):
    """The reward's cost of ``costs`` (:func:`step_costs`) under the weights ``w``
    (a :class:`~formation.env.config.RewardConfig`), ``(A,)``, >= 0."""
    return (
        w.air_cost_per_g * costs["air_used_g"]
        + w.contact_cost * costs["contacts"]
        + w.edge_cost * costs["edge_hits"]
        + w.impact_cost_per_m_s * costs["impact_speed_m_s"]
    )
