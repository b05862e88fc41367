"""State of one environment and what one control step reports.

Promises: :class:`WorldState` holds everything that changes (the sliders with a
leading agent axis, the clock, the lost flags, the command-delay buffer and
cumulative per-agent and per-pair contact records for metrics); :class:`StepEvents` is what one
:func:`formation.world.step` saw, per agent. Both are written for one
environment and batch by ``vmap``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from formation.pytree import pytree_dataclass
from formation.slider import SliderState, initial_slider
from formation.world.contact import separation_m
from formation.world.params import WorldParams, check_agent_axis


@pytree_dataclass
class WorldState:
    """Dynamic state of one environment (``A`` agents, ``N`` thrusters, delay ``D``).

    Attributes:
        sliders: ``SliderState`` with leading axis ``A`` (``state`` is ``(A, 6)``).
        time_s: simulated time, s.
        step: int32 control steps taken.
        lost: ``(A,)`` bool, fell off the table (drop mode); frozen, out of
            contacts and sensing from then on.
        delayed_valve_open: ``(D, A, N)`` bool, the valve patterns of the last
            ``D`` substeps not yet applied (``D = command_delay_substeps``; empty
            when 0); the float open fractions under ``"average"`` actuation.
        collision_count: ``(A,)`` int32, slider-slider contact impulses so far
            (one per pair and substep in which an approaching contact was resolved;
            a sustained push adds one per substep).
        edge_hit_count: ``(A,)`` int32, bumper impulses so far (substeps in which
            the slider hit an edge moving outward).
        air_used_kg: ``(A,)`` air drawn from the tank so far, kg.
        touching: ``(A, A)`` bool, symmetric: the pair was touching at the end of
            the last substep (overlapping before the solver, or still within
            :data:`~formation.world.contact.CONTACT_RELEASE_M` of touching).
        pair_contact_events: ``(A, A)`` int32, symmetric: *contact events* so far,
            touches that began (``touching`` turning True), per pair.
        contact_event_count: ``(A,)`` int32, contact events so far, per agent (the
            row sums of ``pair_contact_events``).
        peak_impact_m_s: ``(A, A)`` symmetric, the largest normal approach speed at
            the start of a touch so far, m/s (0: never touched).
        min_separation_m: ``(A, A)`` symmetric, the smallest centre distance minus
            radii so far, m (0 once the pair has touched; ``inf`` on the diagonal).
        edge_touching: ``(A,)`` bool, past or within ``CONTACT_RELEASE_M`` of a
            bumper at the end of the last substep.
        edge_event_count: ``(A,)`` int32, edge touches that began so far (a slider
            lost over a drop edge counts one).
        latch_root: ``(A,)`` int32, the slider this one is latched to (the root
            of its rigid group, :mod:`formation.world.latch`); -1: a root or free.
        latch_offset: ``(A, 5)`` its fixed pose in the root's body frame,
            ``[x (m), y (m), dtheta (rad), cos dtheta, sin dtheta]``.
    """

    sliders: SliderState
    time_s: jnp.ndarray
    step: jnp.ndarray
    lost: jnp.ndarray
    delayed_valve_open: jnp.ndarray
    collision_count: jnp.ndarray
    edge_hit_count: jnp.ndarray
    air_used_kg: jnp.ndarray
    touching: jnp.ndarray
    pair_contact_events: jnp.ndarray
    contact_event_count: jnp.ndarray
    peak_impact_m_s: jnp.ndarray
    min_separation_m: jnp.ndarray
    edge_touching: jnp.ndarray
    edge_event_count: jnp.ndarray
    latch_root: jnp.ndarray
    latch_offset: jnp.ndarray


@pytree_dataclass
class SubstepTrace:
    """Per-substep record, present only when ``params.trace_substeps`` is True.

    Attributes:
        state: ``(S, A, 6)`` slider states after each substep (edges and
            contacts resolved).
        valve_open: ``(S, A, N)`` bool, the valves that were open (after delay
            and faults); the float open fractions under ``"average"`` actuation.
    """

    state: jnp.ndarray
    valve_open: jnp.ndarray


@pytree_dataclass
class StepEvents:
    """What happened during one control step, per agent.

    Attributes:
        collided_with: ``(A, A)`` bool, symmetric: ``[i, j]`` is True if ``i``
            and ``j`` exchanged a contact impulse in any substep.
        collision_count: ``(A,)`` int32, contact impulses this step.
        touching: ``(A, A)`` bool, symmetric, touching at the end of the step.
        pair_contact_events: ``(A, A)`` int32, symmetric, touches that began this step.
        contact_event_count: ``(A,)`` int32, touches that began this step, per agent.
        impact_speed_m_s: ``(A, A)`` symmetric, the largest normal approach speed
            at the start of a touch this step, m/s (0: no touch began).
        min_separation_m: ``(A, A)`` symmetric, the closest approach this step,
            centre distance minus radii, m (0: touched; ``inf`` on the diagonal).
        edge_hit: ``(A,)`` bool, bounced off an edge in any substep.
        edge_event_count: ``(A,)`` int32, edge touches that began this step.
        grounded: ``(A,)`` bool, grounded at the end of the step.
        newly_grounded: ``(A,)`` bool, grounded during this step.
        lost: ``(A,)`` bool, lost at the end of the step.
        newly_lost: ``(A,)`` bool, fell off during this step.
        saturated: ``(A,)`` bool, the allocator could not reach the commanded
            wrench (``step_wrench`` only; False otherwise).
        air_used_kg: ``(A,)`` air drawn this step, kg.
        valve_open_fraction: ``(A, N)`` fraction of the substeps each valve was open.
        thrust_mean_n: ``(A, N)`` mean thrust each thruster delivered over the
            step (supply pressure, noise and scale errors included), N.
        trace: :class:`SubstepTrace` or None (see ``WorldParams.trace_substeps``).
    """

    collided_with: jnp.ndarray
    collision_count: jnp.ndarray
    touching: jnp.ndarray
    pair_contact_events: jnp.ndarray
    contact_event_count: jnp.ndarray
    impact_speed_m_s: jnp.ndarray
    min_separation_m: jnp.ndarray
    edge_hit: jnp.ndarray
    edge_event_count: jnp.ndarray
    grounded: jnp.ndarray
    newly_grounded: jnp.ndarray
    lost: jnp.ndarray
    newly_lost: jnp.ndarray
    saturated: jnp.ndarray
    air_used_kg: jnp.ndarray
    valve_open_fraction: jnp.ndarray
    thrust_mean_n: jnp.ndarray
    trace: SubstepTrace | None = None


def valve_dtype(params: WorldParams):
    """dtype of a valve pattern: bool under PWM, the float dtype under ``"average"`` actuation."""
    return params.dtype if params.slider.timing.actuation == "average" else jnp.bool_


def initial_world_state(params: WorldParams, states, pressure_bar) -> WorldState:
    """The environment at rest at ``t = 0``.

    Args:
        params: the environment.
        states: ``(A, 6)`` initial ``[x, y, theta, v_x, v_y, r]`` (body-frame velocities).
        pressure_bar: ``(A,)`` (or scalar) initial tank pressures, bar absolute.

    Returns:
        ``WorldState`` with nothing lost, empty counters, an all-closed delay
        buffer, nothing touching and the initial separations as the minima.

    Raises:
        ValueError: if shapes disagree with ``params.n_agents``.
    """
    a, n = params.n_agents, params.n_thrusters
    check_agent_axis(params.slider, a)
    dtype = params.dtype
    states = jnp.asarray(states, dtype)
    if states.shape != (a, 6):
        raise ValueError(f"states must have shape ({a}, 6), got {states.shape}")
    pressure = jnp.broadcast_to(jnp.asarray(pressure_bar, dtype), (a,))
    sliders = jax.vmap(initial_slider)(states, pressure, params.slider)
    return WorldState(
        sliders=sliders,
        time_s=jnp.zeros((), dtype),
        step=jnp.zeros((), jnp.int32),
        lost=jnp.zeros((a,), bool),
        delayed_valve_open=jnp.zeros((params.command_delay_substeps, a, n), valve_dtype(params)),
        collision_count=jnp.zeros((a,), jnp.int32),
        edge_hit_count=jnp.zeros((a,), jnp.int32),
        air_used_kg=jnp.zeros((a,), dtype),
        touching=jnp.zeros((a, a), bool),
        pair_contact_events=jnp.zeros((a, a), jnp.int32),
        contact_event_count=jnp.zeros((a,), jnp.int32),
        peak_impact_m_s=jnp.zeros((a, a), dtype),
        min_separation_m=separation_m(states[:, 0], states[:, 1], params.slider.platform.radius_m),
        edge_touching=jnp.zeros((a,), bool),
        edge_event_count=jnp.zeros((a,), jnp.int32),
        latch_root=jnp.full((a,), -1, jnp.int32),
        latch_offset=jnp.zeros((a, 5), dtype),
    )
