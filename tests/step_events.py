"""A :class:`formation.world.StepEvents` of a step in which nothing happened,
for tests that judge tasks, costs or rewards on hand-made world states (one
builder, so a new event field is added in one place)."""

from __future__ import annotations

import jax.numpy as jnp

from formation.world import StepEvents


def quiet(a: int, **changes) -> StepEvents:
    """``a`` agents, no contact, no edge, nobody grounded or lost, no air
    drawn, no valve open; then ``changes`` (field name -> array)."""
    z, zi, pair = jnp.zeros((a,), bool), jnp.zeros((a,), jnp.int32), jnp.zeros((a, a), bool)
    events = StepEvents(
        collided_with=pair,
        collision_count=zi,
        touching=pair,
        pair_contact_events=jnp.zeros((a, a), jnp.int32),
        contact_event_count=zi,
        impact_speed_m_s=jnp.zeros((a, a)),
        min_separation_m=jnp.full((a, a), jnp.inf),
        edge_hit=z,
        edge_event_count=zi,
        grounded=z,
        newly_grounded=z,
        lost=z,
        newly_lost=z,
        saturated=z,
        air_used_kg=jnp.zeros((a,)),
        valve_open_fraction=jnp.zeros((a, 8)),
        thrust_mean_n=jnp.zeros((a, 8)),
    )
    return events.replace(**changes)
