"""One slider through one control step: PWM, thrust with supply pressure, RK4,
air drawn as the valves actually fire, and grounding.

Everything is written for a single slider and ``vmap``-ed by callers (see
:func:`batched_control_step`). The multi-agent world (``formation.world``)
reuses :func:`substep` inside its own substep loop, where contacts and edges
are resolved between substeps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from formation import air as air_model
from formation import dynamics, pwm
from formation.params import SliderParams
from formation.pytree import pytree_dataclass
from formation.thrusters import actual_wrench_matrix


@pytree_dataclass
class SliderState:
    """Dynamic state of one slider.

    Attributes:
        state: ``(6,)`` ``[x, y, theta, v_x, v_y, r]`` (``formation.dynamics``).
        air: tank contents.
        grounded: bool, the bearings have lost pressure and the slider rests on
            the table (stays so: the tank never refills).
    """

    state: jnp.ndarray
    air: air_model.AirState
    grounded: jnp.ndarray


@pytree_dataclass
class SubstepTrace:
    """What happened in one substep (for metrics and visualization).

    Attributes:
        valve_open: ``(N,)`` bool, the valves that were open.
        thrust_n: ``(N,)`` thrust each valve delivered, N.
        air_used_kg: air drawn in the substep, kg.
    """

    valve_open: jnp.ndarray
    thrust_n: jnp.ndarray
    air_used_kg: jnp.ndarray


def initial_slider(state, pressure_bar, params: SliderParams) -> SliderState:
    """A lifted slider at ``state`` with its tank at ``pressure_bar``."""
    dtype = params.dtype
    return SliderState(
        state=jnp.asarray(state, dtype),
        air=air_model.initial_air(jnp.asarray(pressure_bar, dtype), params.air),
        grounded=~air_model.lifted(jnp.asarray(pressure_bar, dtype), params.air),
    )


def substep(
    params: SliderParams,
    slider: SliderState,
    valve_open: jnp.ndarray,
    accel_inertial_m_s2: jnp.ndarray | None = None,
    thrust_noise: jnp.ndarray | None = None,
    wrench_matrix: jnp.ndarray | None = None,
) -> tuple[SliderState, SubstepTrace]:
    """Advance one slider by one propagation step.

    Args:
        params: the slider's parameters.
        slider: its state.
        valve_open: ``(N,)`` valve commands before faults: bool (PWM output)
            or the float open fraction in ``[0, 1]`` (``"average"`` actuation).
        accel_inertial_m_s2: optional ``(2,)`` external inertial acceleration.
        thrust_noise: optional ``(N,)`` multiplicative thrust factor for this
            substep (1 = no noise).
        wrench_matrix: optional precomputed ``actual_wrench_matrix(thrusters)``
            (constant over a control step; pass it to avoid recomputing it).

    Returns:
        The new state and the substep's trace.
    """
    th = params.thrusters
    dt = params.timing.substep_dt_s
    is_open = pwm.apply_faults(valve_open, th.stuck_closed, th.stuck_open)
    # Nominal thrust per open valve at full supply; hardware errors (magnitude
    # scale, misalignment) live in the actual wrench matrix.
    nominal_full = is_open.astype(th.max_thrust_n.dtype) * th.max_thrust_n
    if thrust_noise is not None:
        nominal_full = nominal_full * thrust_noise
    # The air system (formation.air.substep): the thrust scale of this substep
    # from the supply at its start, the air drawn, and the lift after.
    new_air, air_step = air_model.substep(slider.air, params.air, jnp.sum(nominal_full * th.thrust_scale), dt)
    nominal = nominal_full * air_step.supply_factor
    thrust = nominal * th.thrust_scale
    a = actual_wrench_matrix(th) if wrench_matrix is None else wrench_matrix
    wrench = a @ nominal
    new_state = dynamics.rk4_step(
        slider.state, wrench, params.platform.mass_kg, params.platform.inertia_kg_m2, dt, accel_inertial_m_s2
    )
    lifted = ~slider.grounded
    # A grounded slider rests on the table: friction stops it (docs/model.md).
    new_state = jnp.where(lifted, new_state, slider.state.at[3:].set(0.0))
    grounded = slider.grounded | ~air_step.lifted
    out = SliderState(state=new_state, air=new_air, grounded=grounded)
    return out, SubstepTrace(valve_open=is_open, thrust_n=thrust, air_used_kg=air_step.used_kg)


@pytree_dataclass
class StepSummary:
    """What one slider did over a control step.

    The valve pattern itself is a function of ``on_substeps`` and the faults
    (``formation.pwm``), so it need not be stored per substep.

    Attributes:
        on_substeps: ``(N,)`` int32 PWM on-substeps per period (before faults;
            under ``"average"`` actuation what PWM would have chosen).
        valve_open_s: ``(N,)`` time each valve was open over the step, s.
        impulse_n_s: ``(N,)`` thrust impulse each valve delivered, N s.
        air_used_kg: air drawn over the step, kg.
    """

    on_substeps: jnp.ndarray
    valve_open_s: jnp.ndarray
    impulse_n_s: jnp.ndarray
    air_used_kg: jnp.ndarray


def control_step(
    params: SliderParams,
    slider: SliderState,
    magnitude_n: jnp.ndarray,
    accel_inertial_m_s2: jnp.ndarray | None = None,
) -> tuple[SliderState, StepSummary]:
    """Hold a per-thruster magnitude command for one control step.

    The command (from any allocator) goes through PWM (or its average, per
    ``timing.actuation``, ``formation.pwm``) and drives
    ``timing.substeps_per_control`` substeps.

    Args:
        params: the slider's parameters.
        slider: its state.
        magnitude_n: ``(N,)`` commanded thrust magnitudes, N.
        accel_inertial_m_s2: optional ``(2,)`` external inertial acceleration.

    Returns:
        The state after the control step and its summary.
    """
    timing = params.timing
    dt = timing.substep_dt_s
    on = pwm.on_substeps(magnitude_n, params.thrusters.max_thrust_n, timing)
    a = actual_wrench_matrix(params.thrusters)
    zero_n = jnp.zeros_like(params.thrusters.max_thrust_n)

    pattern = pwm.control_pattern(magnitude_n, params.thrusters.max_thrust_n, timing)

    def body(carry, valve_open):
        s, open_s, impulse, used = carry
        s, tr = substep(params, s, valve_open, accel_inertial_m_s2, wrench_matrix=a)
        return (s, open_s + tr.valve_open * dt, impulse + tr.thrust_n * dt, used + tr.air_used_kg), None

    init = (slider, zero_n, zero_n, jnp.zeros((), zero_n.dtype))
    (s, open_s, impulse, used), _ = jax.lax.scan(body, init, pattern)
    return s, StepSummary(on_substeps=on, valve_open_s=open_s, impulse_n_s=impulse, air_used_kg=used)


def batched_control_step(
    params: SliderParams,
    sliders: SliderState,
    magnitude_n: jnp.ndarray,
    accel_inertial_m_s2: jnp.ndarray | None = None,
) -> tuple[SliderState, StepSummary]:
    """:func:`control_step` over any leading batch shape (agents, environments...).

    Args:
        params: shared by all sliders (scalar ``mass_kg``) or batched with the
            same leading shape as ``sliders``.
        sliders: states with batch shape ``B = sliders.state.shape[:-1]``.
        magnitude_n: ``B + (N,)`` commands, N.
        accel_inertial_m_s2: ``(2,)`` shared or ``B + (2,)``.

    Returns:
        New states and step summaries, both with batch shape ``B``.
    """
    batch = sliders.state.shape[:-1]
    nb = len(batch)
    flat = lambda x: x.reshape((-1,) + x.shape[nb:])  # noqa: E731
    unflat = lambda x: x.reshape(batch + x.shape[1:])  # noqa: E731
    params_batched = params.platform.mass_kg.ndim > 0
    accel_batched = accel_inertial_m_s2 is not None and accel_inertial_m_s2.ndim > 1
    fn = jax.vmap(control_step, in_axes=(0 if params_batched else None, 0, 0, 0 if accel_batched else None))
    out = fn(
        jax.tree.map(flat, params) if params_batched else params,
        jax.tree.map(flat, sliders),
        flat(magnitude_n),
        flat(accel_inertial_m_s2) if accel_batched else accel_inertial_m_s2,
    )
    return jax.tree.map(unflat, out)
