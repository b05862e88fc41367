"""One control step of one environment: command -> PWM -> substeps with edges
and contacts -> new state and events.

Promises:

* :func:`step` holds a per-thruster magnitude command ``(A, N)`` for one control
  step (zero-order hold), turns it into the PWM valve pattern, delays it by
  ``command_delay_substeps`` substeps, applies valve faults, and runs
  ``substeps_per_control`` substeps in ``lax.scan``. Each substep: every lifted,
  not-lost slider is propagated by RK4 with its thrust (supply pressure,
  per-firing noise, hardware errors) and the table's residual gravity, its air
  drawn and grounding checked (the model of :func:`formation.slider.substep`,
  fused for speed, see :func:`step`); then
  ``contact_passes`` Jacobi passes of disc contacts; then the edges, last, so
  no slider ends a substep outside the table.
* :func:`step_wrench` (body wrench ``(A, 3)`` through ``formation.allocation``)
  and :func:`step_motion` (the paper's directed motions, RC mode) wrap it.
* Everything is for one environment; ``jax.vmap`` over environments. The key
  is keyword-only; the same key gives the same result.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from formation import air as air_model
from formation import pwm
from formation.allocation import allocate
from formation.thrusters import actual_wrench_matrix, directed_motion_command
from formation.world.contact import bumper_edges_xy, disc_contacts_xy, drop_edges_xy
from formation.world.params import WorldParams, check_agent_axis, tilt_accel_m_s2
from formation.world.state import StepEvents, SubstepTrace, WorldState


def step(params: WorldParams, state: WorldState, magnitude_n, *, key) -> tuple[WorldState, StepEvents]:
    """Advance one environment by one control step.

    Args:
        params: the environment (``params.slider`` leaves lead with ``A``).
        state: its state.
        magnitude_n: ``(A, N)`` commanded thrust magnitudes, N, held for the
            control step (clipped to ``[0, max_thrust_n]`` by PWM).
        key: PRNG key for the thrust-magnitude noise.

    Returns:
        The state after the control step and its :class:`StepEvents`.

    Raises:
        ValueError: (at trace time) on shapes that disagree with ``params``.

    Implementation (for speed; the model is :func:`formation.slider.substep`'s,
    and ``tests/world`` checks that one agent flies it exactly): the substep
    loop carries every quantity as a separate ``(A,)`` array (no ``(A, 6)``
    stacking, no scatters), carries the *inertial* velocity (the frame RK4
    integrates in and edges and contacts work in; the body-frame velocity is
    rebuilt once at the end) and the tank pressure (computed once per substep,
    after the draw, for the grounding check, and reused by the next substep).
    Everything the valve pattern fixes is computed once per control step: the
    full-supply body wrench and thrust of every substep (the supply factor of
    the substep scales both), so no ``(A, N)`` work is left inside the loop.
    The cos/sin of the heading at the four RK4 stages depend only on the
    heading, yaw rate and torque, so each substep computes the next one's and
    carries them: the loop carry makes XLA evaluate them once (left inline,
    XLA re-evaluated them in every fusion that consumed the RK4 result, which
    made the trigonometry several times the cost of the rest of the substep).
    Results agree with the unfused form to rounding (the arithmetic is
    reordered in places), not bit for bit.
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
    dt = timing.substep_dt_s
    th = sp.thrusters
    air = sp.air

    # The valves of every substep of the step: (S, A, N), after delay and faults.
    pattern = pwm.control_pattern(magnitude_n, th.max_thrust_n, timing)
    if d > 0:
        # Behind the D patterns still pending from the last step.
        full = jnp.concatenate([state.delayed_valve_open, pattern], axis=0)
        pattern, new_buffer = full[:s_count], full[s_count:]
    else:
        new_buffer = state.delayed_valve_open
    is_open = pwm.apply_faults(pattern, th.stuck_closed, th.stuck_open)
    open_f = is_open.astype(dtype)

    # Constant over the control step: per-firing noise, wrench matrices, tilt,
    # and from them the full-supply wrench and thrust of each substep.
    noise = jnp.maximum(1.0 + params.disturbance.thrust_noise_std * jax.random.normal(key, (a, n), dtype), 0.0)
    per_open = th.max_thrust_n * noise  # (A, N) nominal thrust of an open valve at full supply, N
    coef = actual_wrench_matrix(th) * per_open[:, None, :]  # (A, 3, N)
    wrench_full = jnp.einsum("san,akn->ksa", open_f, coef)  # (3, S, A) body wrench at full supply
    thrust_per_open = per_open * th.thrust_scale  # (A, N) delivered thrust at full supply, N
    thrust_full = jnp.einsum("san,an->sa", open_f, thrust_per_open)  # (S, A) total thrust at full supply
    accel = tilt_accel_m_s2(params.table)
    gx, gy = accel[0], accel[1]
    mass = sp.platform.mass_kg
    inertia = sp.platform.inertia_kg_m2
    inv_mass = 1.0 / mass
    radius = sp.platform.radius_m
    size = params.table.size_m
    half = 0.5 * dt
    sixth = dt / 6.0

    def stage_trig(theta, r, supply, tau_full):
        """cos and sin of the heading at the four RK4 stages: they depend on
        the heading, the yaw rate and the torque only, not on the forces."""
        alpha = supply * tau_full / inertia
        r2 = r + half * alpha  # the yaw rate of stages 2 and 3
        angles = (theta, theta + half * r, theta + half * r2, theta + dt * r2)
        return tuple(t for a_ in angles for t in (jnp.cos(a_), jnp.sin(a_)))

    def rk4(x, y, theta, vx, vy, r, fx, fy, tau, trig):
        """:func:`formation.dynamics.rk4_step` in inertial-velocity coordinates,
        with the stages' cos and sin from :func:`stage_trig`."""
        alpha = tau / inertia
        cs = iter(zip(trig[0::2], trig[1::2]))

        def f(vx, vy, r):
            c, s = next(cs)
            return vx, vy, r, (c * fx - s * fy) / mass + gx, (s * fx + c * fy) / mass + gy, alpha

        z = (x, y, theta, vx, vy, r)
        k1 = f(vx, vy, r)
        z2 = [zi + half * ki for zi, ki in zip(z, k1)]
        k2 = f(*z2[3:])
        z3 = [zi + half * ki for zi, ki in zip(z, k2)]
        k3 = f(*z3[3:])
        z4 = [zi + dt * ki for zi, ki in zip(z, k3)]
        k4 = f(*z4[3:])
        return [zi + sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4) for zi, a1, a2, a3, a4 in zip(z, k1, k2, k3, k4)]

    def body(carry, xs):
        (x, y, theta, vx, vy, r, tank, grounded, lost,
         contact, n_contact, edge, n_edge, used_sum, trig) = carry  # fmt: skip
        fx_full, fy_full, tau_full, thrust_k, tau_full_next = xs
        # Air (formation.air.substep): thrust scale, draw, lift (lost sliders draw none).
        new_tank, air_step = air_model.substep(tank, air, thrust_k, dt)
        supply = air_step.supply_factor
        nx, ny, ntheta, nvx, nvy, nr = rk4(
            x, y, theta, vx, vy, r, supply * fx_full, supply * fy_full, supply * tau_full, trig
        )
        # A grounded slider rests on the table: friction stops it; a lost one is frozen.
        moving = ~grounded & ~lost
        stopped = grounded & ~lost
        x = jnp.where(moving, nx, x)
        y = jnp.where(moving, ny, y)
        theta = jnp.where(moving, ntheta, theta)
        vx = jnp.where(moving, nvx, jnp.where(stopped, 0.0, vx))
        vy = jnp.where(moving, nvy, jnp.where(stopped, 0.0, vy))
        r = jnp.where(moving, nr, jnp.where(stopped, 0.0, r))
        used = jnp.where(lost, 0.0, air_step.used_kg)
        tank = jax.tree.map(lambda old, new: jnp.where(lost, old, new), tank, new_tank)
        grounded = grounded | (~lost & ~air_step.lifted)
        active = ~lost
        hit_contact = jnp.zeros((a, a), bool)
        if a > 1:
            w = jnp.where(grounded, 0.0, inv_mass)
            for _ in range(params.contact_passes):
                x, y, vx, vy, hit = disc_contacts_xy(x, y, vx, vy, radius, w, params.contact_restitution, active)
                hit_contact = hit_contact | hit
        # Edges last: whatever RK4 and the contact corrections did, every disc
        # ends the substep inside the table (bumper) or is lost (drop).
        if params.edge_mode == "bumper":
            x, y, vx, vy, hit_edge = bumper_edges_xy(x, y, vx, vy, radius, size, params.table.edge_restitution, active)
            new_lost = lost
        else:
            x, y, vx, vy, hit_edge = drop_edges_xy(x, y, vx, vy, size, active)
            new_lost = lost | hit_edge
        carry = (
            x, y, theta, vx, vy, r, tank, grounded, new_lost,
            contact | hit_contact,
            n_contact + jnp.sum(hit_contact, axis=1, dtype=jnp.int32),
            edge | hit_edge,
            n_edge + hit_edge.astype(jnp.int32),
            used_sum + used,
            # The next substep's stage cos/sin, computed here so that the loop
            # carry holds them: XLA then evaluates each once, instead of
            # re-evaluating them inside every fusion that needs the RK4 result.
            stage_trig(theta, r, air_model.supply_factor(tank, air), tau_full_next),
        )  # fmt: skip
        ys = {"supply": jnp.where(lost, 0.0, supply), "alive": active}
        if params.trace_substeps:
            c, s = jnp.cos(theta), jnp.sin(theta)
            ys["state"] = jnp.stack([x, y, theta, c * vx + s * vy, -s * vx + c * vy, r], axis=-1)
        return carry, ys

    sliders = state.sliders
    s6 = sliders.state
    theta0 = s6[:, 2]
    c0, s0 = jnp.cos(theta0), jnp.sin(theta0)
    vbx0, vby0 = s6[:, 3], s6[:, 4]
    init = (
        s6[:, 0],
        s6[:, 1],
        theta0,
        vbx0 * c0 - vby0 * s0,
        vbx0 * s0 + vby0 * c0,
        s6[:, 5],
        sliders.air,
        sliders.grounded,
        state.lost,
        jnp.zeros((a, a), bool),
        jnp.zeros((a,), jnp.int32),
        jnp.zeros((a,), bool),
        jnp.zeros((a,), jnp.int32),
        jnp.zeros((a,), dtype),
        stage_trig(theta0, s6[:, 5], air_model.supply_factor(sliders.air, air), wrench_full[2, 0]),
    )
    tau_next = jnp.concatenate([wrench_full[2, 1:], jnp.zeros_like(wrench_full[2, :1])], axis=0)
    xs = (wrench_full[0], wrench_full[1], wrench_full[2], thrust_full, tau_next)
    carry, ys = jax.lax.scan(body, init, xs)
    x, y, theta, vx, vy, r, tank, grounded, lost, contact, n_contact, edge, n_edge, used_sum, _ = carry
    c, s = jnp.cos(theta), jnp.sin(theta)
    # Sliders lost before this step keep their state bit for bit.
    vbx = jnp.where(state.lost, vbx0, c * vx + s * vy)
    vby = jnp.where(state.lost, vby0, -s * vx + c * vy)
    new_sliders = sliders.replace(
        state=jnp.stack([x, y, theta, vbx, vby, r], axis=-1),
        air=tank,
        grounded=grounded,
    )
    new_state = state.replace(
        sliders=new_sliders,
        time_s=state.time_s + jnp.asarray(timing.control_dt_s, dtype),
        step=state.step + 1,
        lost=lost,
        delayed_valve_open=new_buffer,
        collision_count=state.collision_count + n_contact,
        edge_hit_count=state.edge_hit_count + n_edge,
        air_used_kg=state.air_used_kg + used_sum,
    )
    alive = ys["alive"]
    valve_open = jnp.where(alive[:, :, None], is_open, jnp.zeros_like(is_open))
    trace = SubstepTrace(state=ys["state"], valve_open=valve_open) if params.trace_substeps else None
    events = StepEvents(
        collided_with=contact,
        collision_count=n_contact,
        edge_hit=edge,
        grounded=grounded,
        newly_grounded=grounded & ~sliders.grounded,
        lost=lost,
        newly_lost=lost & ~state.lost,
        saturated=jnp.zeros((a,), bool),
        air_used_kg=used_sum,
        valve_open_fraction=jnp.sum(valve_open, axis=0, dtype=dtype) / s_count,
        thrust_mean_n=thrust_per_open * jnp.einsum("san,sa->an", open_f, ys["supply"]) / s_count,
        trace=trace,
    )
    return new_state, events


def step_wrench(params: WorldParams, state: WorldState, wrench, *, key) -> tuple[WorldState, StepEvents]:
    """:func:`step` with a body-wrench command, allocated to thrusters.

    Args:
        params: the environment.
        state: its state.
        wrench: ``(A, 3)`` body wrench ``[f_x (N), f_y (N), tau (N m)]`` per agent.
        key: PRNG key (thrust noise).

    Returns:
        As :func:`step`; ``events.saturated`` is the allocator's flag.
    """
    wrench = jnp.asarray(wrench, params.dtype)
    if wrench.shape != (params.n_agents, 3):
        raise ValueError(f"wrench must have shape ({params.n_agents}, 3), got {wrench.shape}")
    result = jax.vmap(allocate)(params.slider.thrusters, wrench)
    new_state, events = step(params, state, result.thrust_n, key=key)
    saturated = jnp.broadcast_to(jnp.asarray(result.saturated, bool), (params.n_agents,))
    return new_state, events.replace(saturated=saturated)


def step_motion(params: WorldParams, state: WorldState, motion, *, key) -> tuple[WorldState, StepEvents]:
    """:func:`step` with the paper's directed motions (RC mode).

    Args:
        params: the environment.
        state: its state.
        motion: ``(A,)`` int index into ``formation.thrusters.MOTION_NAMES``;
            ``6`` is no motion.
        key: PRNG key (thrust noise).

    Returns:
        As :func:`step`.
    """
    motion = jnp.asarray(motion, jnp.int32)
    if motion.shape != (params.n_agents,):
        raise ValueError(f"motion must have shape ({params.n_agents},), got {motion.shape}")
    magnitude = jax.vmap(directed_motion_command)(motion, params.slider.thrusters)
    return step(params, state, magnitude, key=key)
