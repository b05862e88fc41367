"""One control step of one environment: command -> PWM -> substeps with edges
and contacts -> new state and events.

Promises:

* :func:`step` holds a per-thruster magnitude command ``(A, N)`` for one control
  step (zero-order hold), turns it into the valve pattern (``formation.pwm``,
  per ``timing.actuation``), delays it by ``command_delay_substeps`` substeps,
  applies valve faults, and runs ``substeps_per_control`` substeps in
  ``lax.scan``. Each substep: every lifted, not-lost slider goes through
  :func:`formation.slider.flight_substep` (the slider model itself: air
  system, RK4 with its thrust, per-firing noise, hardware errors and the
  table's residual gravity, grounding); then ``contact_passes`` Jacobi passes
  of disc contacts (skipped when no pair is within reach or touching,
  :func:`formation.world.contact.any_overlap`); then the edges, last, so no
  slider ends a substep outside the table.
* Docking latches (:mod:`formation.world.latch`): each substep, right after
  the flight substep, latched sliders are projected onto their group's rigid
  motion (momentum-conserving); members of a group exchange no impulses.
* Contact that counts: before the impulses each substep the pairs' touching
  state is updated (:func:`formation.world.contact.touches`); a touch that
  begins is a *contact event* (counted per pair and agent, with its normal
  approach speed), a sustained push is one event. The closest approach of
  every pair is carried over the run (every substep below
  ``broadphase.SWEEP_MIN_AGENTS`` agents, from the gate's distances; sampled
  each control step above). Edge touches likewise.
* :func:`step_wrench` (body wrench ``(A, 3)`` through ``formation.allocation``)
  and :func:`step_motion` (the paper's directed motions, RC mode) wrap it.
* Everything is for one environment; ``jax.vmap`` over environments. The key
  is keyword-only; the same key gives the same result.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import PRNGKeyArray

from formation import pwm
from formation import slider as slider_model
from formation.allocation import allocate
from formation.buffered import SEQUENTIAL_BUFFER_BYTES
from formation.shapes import AgentInts, Magnitudes, Wrench
from formation.thrusters import directed_motion_command
from formation.world import broadphase, latch, substeps
from formation.world.contact import separation_m
from formation.world.freeflight import force_bound_n, free_flight, pattern_force_bound_n
from formation.world.params import WorldParams, check_agent_axis, tilt_accel_m_s2
from formation.world.plain import plain_or_masked
from formation.world.state import StepEvents, SubstepTrace, WorldState
from formation.world.valves import ValveCommand, ValvePattern


def _loops(operand, consts, plain: bool = False):
    """The full substep loop if the step needs it, else the free one."""
    needs, operand = operand
    full = functools.partial(substeps.full_substeps, plain=plain)
    free = functools.partial(substeps.free_substeps, plain=plain)
    return broadphase.batch_cond(needs, full, free, operand, consts)


_loops_plain = functools.partial(_loops, plain=True)


def _held(carry: substeps.WorldCarry, in_use) -> jnp.ndarray:
    """Whether some slider is grounded or lost in ``carry``, in an
    environment in use: at a step's start, the plain loop may not run; at
    its end, its result may not be the model's (formation.world.plain)."""
    held = jnp.any(carry.flight.grounded | carry.lost)
    return held if in_use is None else held & in_use


def _needs_masks(operand, consts, out) -> jnp.ndarray:
    """:func:`_held` at the step's end (``in_use`` is the last of ``consts``)."""
    return _held(out[0], consts[-1])


def step(
    params: WorldParams, state: WorldState, magnitude_n: Magnitudes, *, key: PRNGKeyArray, in_use=None
) -> tuple[WorldState, StepEvents]:
    """Advance one environment by one control step.

    Args:
        params: the environment (``params.slider`` leaves lead with ``A``).
        state: its state.
        magnitude_n: ``(A, N)`` commanded thrust magnitudes, N, held for the
            control step (clipped to ``[0, max_thrust_n]`` by PWM).
        key: PRNG key for the thrust-magnitude noise.
        in_use: scalar bool, or None (the same as True). False says the
            caller discards this step's result (a batched rollout's finished
            run, kept frozen): under ``vmap`` such an environment then opens
            no contact or weld gate and needs no full loop for the batch, and
            its own result is not the model's. The others' are unchanged bit
            for bit.

    Returns:
        The state after the control step and its :class:`StepEvents`.

    Raises:
        ValueError: (at trace time) on shapes that disagree with ``params``.

    The substep is :func:`formation.slider.flight_substep` over the ``(A,)``
    agents, so the world and :func:`formation.slider.control_step` fly one
    model (``tests/world`` checks it). Everything the valve pattern fixes (the
    full-supply wrench and thrust of every substep) is computed once per
    control step; the heading's cos/sin are computed once per control step and
    carried; the only trigonometry of a step.
    """
    sp = params.slider
    timing = sp.timing
    a, n = params.n_agents, params.n_thrusters
    check_agent_axis(sp, a)
    dtype = params.dtype
    magnitude_n = jnp.asarray(magnitude_n, dtype)
    if magnitude_n.shape != (a, n):
        raise ValueError(f"magnitude_n must have shape ({a}, {n}), got {magnitude_n.shape}")
    s_count = timing.substeps_per_control
    d = params.command_delay_substeps
    th = sp.thrusters

    if params.substep_chunk and d == 0:
        # Small programs (the PettingZoo adapter sets substep_chunk): no
        # (S, A, N) pattern; each block of substeps expands the command into
        # its own rows, the same values (formation.world.valves.ValveCommand).
        valves = ValveCommand(command=pwm.control_command(magnitude_n, th.max_thrust_n, timing), time_s=state.time_s)
        new_buffer = state.delayed_valve_open
    else:
        # The valves of every substep of the step: (S, A, N), after delay and faults.
        command = pwm.control_command(magnitude_n, th.max_thrust_n, timing)
        pattern = pwm.block_pattern(command, jnp.arange(s_count, dtype=jnp.int32), timing)
        if d > 0:
            # Behind the D patterns still pending from the last step.
            full = jnp.concatenate([state.delayed_valve_open, pattern], axis=0)
            pattern, new_buffer = full[:s_count], full[s_count:]
        else:
            new_buffer = state.delayed_valve_open
        begun = pwm.faults_begun(th.fault_start_s, state.time_s, timing)
        valves = is_open = pwm.apply_faults(pattern, th.stuck_closed, th.stuck_open, begun)
        period = timing.substeps_per_period
        if d == 0 and period < s_count and s_count % period == 0:
            # Without delay the pattern repeats every PWM period unless a
            # stuck valve's fault begins inside the step (formation.world.valves.ValvePattern).
            # Counted in floats: with parameters fixed at trace time and no
            # stuck valve, the boolean form is a constant of the batch's
            # shape, which XLA folded for 2.4 s of each compile (x * 0.0
            # is no constant: it is NaN for a NaN x).
            stuck = (th.stuck_closed | th.stuck_open).astype(dtype)
            onsets = jnp.sum(stuck * (begun[0] != begun[-1]).astype(dtype))
            valves = ValvePattern(is_open=is_open, periodic=onsets == 0, command=command, time_s=state.time_s)

    # Constant over the control step: per-firing noise, and from it the
    # full-supply wrench and thrust of each substep; the rigid body and tilt.
    noise = jnp.maximum(1.0 + params.disturbance.thrust_noise_std * jax.random.normal(key, (a, n), dtype), 0.0)
    coef, thrust_per_open = slider_model.drive_weights(th, noise)
    accel = tilt_accel_m_s2(params.table)
    body = slider_model.body_of(sp, jnp.broadcast_to(accel, (a, 2)))

    group = latch.group_of(state.latch_root)
    sliders = state.sliders
    init = substeps.WorldCarry(
        flight=slider_model.FlightCarry(
            kin=slider_model.kinematics_of(sliders.state, sliders.pose_residual), air=sliders.air, grounded=sliders.grounded
        ),
        lost=state.lost,
        contact=jnp.zeros((a, a), bool),
        n_contact=jnp.zeros((a,), jnp.int32),
        touching=state.touching,
        pair_events=jnp.zeros((a, a), jnp.int32),
        impact=jnp.zeros((a, a), dtype),
        min_dist2=jnp.full((a, a), jnp.inf, dtype),
        edge=jnp.zeros((a,), bool),
        n_edge=jnp.zeros((a,), jnp.int32),
        edge_touching=state.edge_touching,
        n_edge_events=jnp.zeros((a,), jnp.int32),
        used_kg=jnp.zeros((a,), dtype),
    )
    # One conservative test per control step (:func:`free_flight`): when no
    # slider can reach another, an edge or a latch within the step, the
    # substeps run without the contact, edge and weld work, which would all
    # be exact no-ops (one branch per batch under vmap: the full loop runs if
    # any environment needs it).
    # The per-substep drive is summed inside the branch (_drive): its
    # weights reach it as operands, computed once (else XLA CPU fuses the
    # noise's normal deviates into each of the S x N terms).
    consts = (params, body, group, state.latch_root, state.latch_offset, coef, thrust_per_open, in_use)
    # The force bound from the PWM pattern's structure (as tight as the
    # largest substep's force, which the looser "every valve that opens at
    # all" bound is not: opposed or couple-forming valves add up in it, and
    # fewer steps passed the test), unless a command delay mixes two steps.
    if d == 0 and params.substep_chunk and a * n * n * jnp.dtype(dtype).itemsize > SEQUENTIAL_BUFFER_BYTES:
        # Small programs (the adapter): slider by slider, so that the bound's
        # (A, N, N) valve sets are no buffer over XLA:CPU's sequential limit.
        # Only which loop runs depends on the bound, and both loops give the
        # same bits where it clears the step (formation.world.substeps).
        force_n = jnp.concatenate(
            [pattern_force_bound_n(*jax.tree.map(lambda x: x[i : i + 1], (magnitude_n, th, coef)), timing) for i in range(a)]
        )
    elif d == 0:
        force_n = pattern_force_bound_n(magnitude_n, th, coef, timing)
    else:
        force_n = force_bound_n(is_open, coef)
    needs = ~free_flight(params, state, force_n, body)
    if in_use is not None:
        needs = needs & in_use
    # Large batches with no slider grounded or lost at the step's start fly
    # the loop without the grounding and freezing selects, and again with
    # them if one grounded or was lost during the step (formation.world.plain:
    # the same bits either way).
    ok = ~_held(init, in_use)
    carry, ys = plain_or_masked(ok, _needs_masks, _loops_plain, _loops, (needs, (init, valves)), consts, n_sliders=a)
    new6, residual = slider_model.state_of(carry.flight.kin)
    # Sliders lost before this step keep their state bit for bit.
    was_lost = state.lost[:, None]
    new_sliders = sliders.replace(
        state=jnp.where(was_lost, sliders.state, new6),
        pose_residual=jnp.where(was_lost, sliders.pose_residual, residual),
        air=carry.flight.air,
        grounded=carry.flight.grounded,
    )
    lost = carry.lost
    radius = sp.platform.radius_m
    if a < broadphase.SWEEP_MIN_AGENTS:
        gap = jnp.sqrt(carry.min_dist2) - radius[:, None] - radius[None, :]
    else:
        # Large tables: the sweep has no all-pairs distances; sampled at the
        # end of the control step (touches still give 0 below).
        gap = separation_m(new6[:, 0], new6[:, 1], radius)
        gap = jnp.where(lost[:, None] | lost[None, :], jnp.inf, gap)
    # A pair that touched this step came to 0 (the solver's overlap is not reported).
    gap = jnp.where(carry.pair_events > 0, 0.0, jnp.maximum(gap, 0.0))
    pair_events = state.pair_contact_events + carry.pair_events
    new_state = state.replace(
        sliders=new_sliders,
        time_s=state.time_s + jnp.asarray(timing.control_dt_s, dtype),
        step=state.step + 1,
        lost=lost,
        delayed_valve_open=new_buffer,
        collision_count=state.collision_count + carry.n_contact,
        edge_hit_count=state.edge_hit_count + carry.n_edge,
        air_used_kg=state.air_used_kg + carry.used_kg,
        touching=carry.touching,
        pair_contact_events=pair_events,
        contact_event_count=state.contact_event_count + jnp.sum(carry.pair_events, axis=1, dtype=jnp.int32),
        peak_impact_m_s=jnp.maximum(state.peak_impact_m_s, carry.impact),
        min_separation_m=jnp.minimum(state.min_separation_m, gap),
        edge_touching=carry.edge_touching,
        edge_event_count=state.edge_event_count + carry.n_edge_events,
        # A weld breaks when its member, or its root, is lost.
        latch_root=jnp.where(lost | lost[group], -1, state.latch_root).astype(jnp.int32),
    )
    trace = SubstepTrace(state=ys["state"], valve_open=ys["valve_open"]) if params.trace_substeps else None
    grounded = carry.flight.grounded
    events = StepEvents(
        collided_with=carry.contact,
        collision_count=carry.n_contact,
        touching=carry.touching,
        pair_contact_events=carry.pair_events,
        contact_event_count=jnp.sum(carry.pair_events, axis=1, dtype=jnp.int32),
        impact_speed_m_s=carry.impact,
        min_separation_m=gap,
        edge_hit=carry.edge,
        edge_event_count=carry.n_edge_events,
        grounded=grounded,
        newly_grounded=grounded & ~sliders.grounded,
        lost=lost,
        newly_lost=lost & ~state.lost,
        saturated=jnp.zeros((a,), bool),
        air_used_kg=carry.used_kg,
        valve_open_fraction=ys["valve_open_sum"] / s_count,
        thrust_mean_n=thrust_per_open * ys["supply_open_sum"] / s_count,
        trace=trace,
    )
    return new_state, events


def step_wrench(
    params: WorldParams, state: WorldState, wrench: Wrench, *, key: PRNGKeyArray, in_use=None
) -> tuple[WorldState, StepEvents]:
    """:func:`step` with a body-wrench command, allocated to thrusters.

    Args:
        params: the environment.
        state: its state.
        wrench: ``(A, 3)`` body wrench ``[f_x (N), f_y (N), tau (N m)]`` per agent.
        key: PRNG key (thrust noise).
        in_use: as :func:`step`.

    Returns:
        As :func:`step`; ``events.saturated`` is the allocator's flag.
    """
    wrench = jnp.asarray(wrench, params.dtype)
    if wrench.shape != (params.n_agents, 3):
        raise ValueError(f"wrench must have shape ({params.n_agents}, 3), got {wrench.shape}")
    # The allocator knows a fault from its onset (at the step's start) on.
    th = params.slider.thrusters
    begun = state.time_s >= th.fault_start_s - 0.5 * params.slider.timing.substep_dt_s
    th = th.replace(stuck_closed=th.stuck_closed & begun, stuck_open=th.stuck_open & begun)
    result = jax.vmap(allocate)(th, wrench)
    new_state, events = step(params, state, result.thrust_n, key=key, in_use=in_use)
    saturated = jnp.broadcast_to(jnp.asarray(result.saturated, bool), (params.n_agents,))
    return new_state, events.replace(saturated=saturated)


def step_motion(
    params: WorldParams, state: WorldState, motion: AgentInts, *, key: PRNGKeyArray, in_use=None
) -> tuple[WorldState, StepEvents]:
    """:func:`step` with the paper's directed motions (RC mode).

    Args:
        params: the environment.
        state: its state.
        motion: ``(A,)`` int index into ``formation.thrusters.MOTION_NAMES``;
            ``len(MOTION_NAMES)`` is no motion.
        key: PRNG key (thrust noise).
        in_use: as :func:`step`.

    Returns:
        As :func:`step`.
    """
    motion = jnp.asarray(motion, jnp.int32)
    if motion.shape != (params.n_agents,):
        raise ValueError(f"motion must have shape ({params.n_agents},), got {motion.shape}")
    magnitude = jax.vmap(directed_motion_command)(motion, params.slider.thrusters)
    return step(params, state, magnitude, key=key, in_use=in_use)
