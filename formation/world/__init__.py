"""One environment of ``A`` sliders on a table: edges, contacts, sensing,
disturbances, events (``docs/world.md``; the contract is in
``docs/architecture.md``).

Written for one environment; ``jax.vmap`` over environments::

    params = default_world_params(4)
    state = initial_world_state(params, states, 200.0)
    state, events = step(params, state, magnitude_n, key=key)
    obs = sense(params, state, key=key)

A jitted batched program flies as pieces of its batch from as many threads
at once (``in_pieces``: both cores busy at one core's CPU cost).
"""

from formation.world.contact import bumper_edges, disc_contacts, drop_edges
from formation.world.params import (
    EDGE_MODES,
    STANDARD_GRAVITY_M_S2,
    DisturbanceParams,
    SensingParams,
    TableParams,
    WorldParams,
    agent_slider_params,
    default_disturbance,
    default_sensing,
    default_table,
    default_world_params,
    tilt_accel_m_s2,
)
from formation.world.pieces import default_pieces, in_pieces
from formation.world.sensing import Observation, sense, visible, wrap_angle
from formation.world.state import StepEvents, SubstepTrace, WorldState, initial_world_state
from formation.world.step import step, step_motion, step_wrench

__all__ = [
    "EDGE_MODES",
    "STANDARD_GRAVITY_M_S2",
    "DisturbanceParams",
    "Observation",
    "SensingParams",
    "StepEvents",
    "SubstepTrace",
    "TableParams",
    "WorldParams",
    "WorldState",
    "agent_slider_params",
    "bumper_edges",
    "default_disturbance",
    "default_pieces",
    "default_sensing",
    "default_table",
    "default_world_params",
    "disc_contacts",
    "drop_edges",
    "in_pieces",
    "initial_world_state",
    "sense",
    "step",
    "step_motion",
    "step_wrench",
    "tilt_accel_m_s2",
    "visible",
    "wrap_angle",
]
