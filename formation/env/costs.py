"""What one control step cost each agent in air and contact, and its price in
reward (``docs/env.md``, "Rewards": the defaults and why).

Promises:

* :func:`step_costs` reads only what the world reported (the world state
  before the step and its :class:`~formation.world.StepEvents`): per agent
  ``air_used_g``, ``contacts`` (contact events: slider-slider touches that
  began this step, a sustained push is one; the sweep's ``contact_events``
  counts the same), ``edge_hits`` (bumper touches that began, the sweep's
  ``edge_events``) and ``impact_speed_m_s``.
* ``impact_speed_m_s`` is the step's hardest impact: the largest normal
  approach speed at the start of a touch with another slider (the world's
  ``impact_speed_m_s``) and, for a bumper touch, the agent's own speed at the
  start of the step (an upper bound of its normal speed: the wall does not
  move). Zero without a touch.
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


def step_costs(ws0, events) -> dict:
    """Air, contact and edge quantities of one step, each ``(A,)``.

    Args:
        ws0: the world state before the step.
        events: the step's :class:`~formation.world.StepEvents`.
    """
    dtype = ws0.sliders.state.dtype
    pair_speed = jnp.max(events.impact_speed_m_s, axis=-1)  # 0 where no touch began
    v0 = dynamics.inertial_velocity(ws0.sliders.state)  # (A, 2) m/s, before the step
    edge_speed = jnp.where(events.edge_event_count > 0, jnp.linalg.norm(v0, axis=-1), 0.0)
    return {
        "air_used_g": jnp.asarray(1000.0 * events.air_used_kg, dtype),
        "contacts": jnp.asarray(events.contact_event_count, dtype),
        "edge_hits": jnp.asarray(events.edge_event_count, dtype),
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
