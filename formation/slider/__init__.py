"""One slider through one control step: PWM (or its average), thrust with
supply pressure, RK4, air drawn as the valves actually fire, and grounding.

Promises:

* The *stages* of a substep (:mod:`formation.slider.stages`, re-exported
  here: :func:`drive_of`, :func:`flight_substep`, :func:`kinematics_of`,
  :func:`state_of`, :func:`body_of` and their carries) are written once, on
  separate arrays of any batch shape ``B``; :mod:`formation.world` builds its
  substep loop from them (it adds contacts and edges between substeps).
* :func:`control_step` (one slider; ``vmap`` it, or use
  :func:`batched_control_step`) and :func:`substep` (one substep) are the
  public entry points; ``timing.actuation`` ("pwm" or "average",
  ``formation.pwm``) is honoured by both.
* Float32 holds a whole flight: position and heading are carried as
  compensated pairs (``SliderState.pose_residual``), so a 7-minute spin at
  0.8 rad/s stays within 1e-3 rad and 1 mm of float64 (``docs/model.md``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from formation import air as air_model
from formation import pwm
from formation.params import SliderParams
from formation.pytree import pytree_dataclass
from formation.slider.stages import (
    Body,
    Drive,
    FlightCarry,
    Kinematics,
    body_of,
    drive_of,
    drive_sums,
    drive_weights,
    flight_substep,
    kinematics_of,
    state_of,
)

__all__ = [
    "Body",
    "Drive",
    "FlightCarry",
    "Kinematics",
    "SliderState",
    "StepSummary",
    "SubstepTrace",
    "batched_control_step",
    "body_of",
    "control_step",
    "drive_of",
    "drive_sums",
    "drive_weights",
    "flight_substep",
    "initial_slider",
    "kinematics_of",
    "state_of",
    "substep",
]


@pytree_dataclass
class SliderState:
    """Dynamic state of one slider.

    Attributes:
        state: ``(6,)`` ``[x, y, theta, v_x, v_y, r]`` (``formation.dynamics``);
            the heading is wrapped into ``[-pi, pi]`` after every control step.
        air: tank contents (opaque to this module: ``formation.air``).
        grounded: bool, the bearings have lost pressure and the slider rests on
            the table (stays so: the tank never refills).
        pose_residual: ``(3,)`` low-order parts of ``x, y, theta`` (m, m, rad):
            the pose is ``state[:3] + pose_residual``, to float32's resolution
            of each substep's increment (``formation.dynamics.compensated_add``).
    """

    state: jnp.ndarray
    air: air_model.AirState
    grounded: jnp.ndarray
    pose_residual: jnp.ndarray


@pytree_dataclass
class SubstepTrace:
    """What happened in one substep (for metrics and visualization).

    Attributes:
        valve_open: ``(N,)`` the valves that were open (bool; the float open
            fraction under ``"average"`` actuation).
        thrust_n: ``(N,)`` thrust each valve delivered, N.
        air_used_kg: air drawn in the substep, kg.
    """

    valve_open: jnp.ndarray
    thrust_n: jnp.ndarray
    air_used_kg: jnp.ndarray


def initial_slider(state, pressure_bar, params: SliderParams) -> SliderState:
    """A lifted slider at ``state`` with its tank at ``pressure_bar``."""
    dtype = params.dtype
    state = jnp.asarray(state, dtype)
    return SliderState(
        state=state,
        air=air_model.initial_air(jnp.asarray(pressure_bar, dtype), params.air),
        grounded=~air_model.lifted(jnp.asarray(pressure_bar, dtype), params.air),
        pose_residual=jnp.zeros(state.shape[:-1] + (3,), dtype),
    )


def substep(
    params: SliderParams,
    slider: SliderState,
    valve_open: jnp.ndarray,
    accel_inertial_m_s2: jnp.ndarray | None = None,
    thrust_noise: jnp.ndarray | None = None,
    wrench_matrix: jnp.ndarray | None = None,
) -> tuple[SliderState, SubstepTrace]:
    """Advance one slider by one propagation step (the stages above, once).

    Args:
        params: the slider's parameters.
        slider: its state.
        valve_open: ``(N,)`` valve commands before faults: bool (PWM output)
            or the float open fraction in ``[0, 1]`` (``"average"`` actuation).
        accel_inertial_m_s2: optional ``(2,)`` external inertial acceleration.
        thrust_noise: optional ``(N,)`` multiplicative thrust factor for this
            substep (1 = no noise).
        wrench_matrix: unused (kept for callers; the wrench matrix now comes
            from :func:`drive_of`).

    Returns:
        The new state and the substep's trace.
    """
    del wrench_matrix
    th = params.thrusters
    is_open = pwm.apply_faults(valve_open, th.stuck_closed, th.stuck_open)
    drive, per_open = drive_of(th, is_open[None], thrust_noise)
    carry = FlightCarry(kin=kinematics_of(slider.state, slider.pose_residual), air=slider.air, grounded=slider.grounded)
    carry, supply, used = flight_substep(params, body_of(params, accel_inertial_m_s2), carry, jax.tree.map(lambda v: v[0], drive))
    state, residual = state_of(carry.kin)
    out = SliderState(state=state, air=carry.air, grounded=carry.grounded, pose_residual=residual)
    thrust = is_open.astype(per_open.dtype) * per_open * supply
    return out, SubstepTrace(valve_open=is_open, thrust_n=thrust, air_used_kg=used)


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
    magnitude_n: Float[Array, " n"],
    accel_inertial_m_s2: Float[Array, "2"] | None = None,
) -> tuple[SliderState, StepSummary]:
    """Hold a per-thruster magnitude command for one control step.

    The command (from any allocator) goes through PWM (or its average, per
    ``timing.actuation``, ``formation.pwm``) and drives
    ``timing.substeps_per_control`` substeps of :func:`flight_substep`.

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
    th = params.thrusters
    on = pwm.on_substeps(magnitude_n, th.max_thrust_n, timing)
    is_open = pwm.apply_faults(pwm.control_pattern(magnitude_n, th.max_thrust_n, timing), th.stuck_closed, th.stuck_open)
    drive, per_open = drive_of(th, is_open)
    body = body_of(params, accel_inertial_m_s2)

    def one(carry, xs):
        xs, index = xs
        carry, supply, used = flight_substep(params, body, carry, xs, index=index)
        return carry, (supply, used)

    init = FlightCarry(kin=kinematics_of(slider.state, slider.pose_residual), air=slider.air, grounded=slider.grounded)
    carry, (supply, used) = jax.lax.scan(one, init, (drive, jnp.arange(timing.substeps_per_control, dtype=jnp.int32)))
    state, residual = state_of(carry.kin)
    open_f = is_open.astype(per_open.dtype)
    summary = StepSummary(
        on_substeps=on,
        valve_open_s=jnp.sum(open_f, axis=0) * dt,
        impulse_n_s=per_open * jnp.einsum("sn,s->n", open_f, supply) * dt,
        air_used_kg=jnp.sum(used),
    )
    return SliderState(state=state, air=carry.air, grounded=carry.grounded, pose_residual=residual), summary


def batched_control_step(
    params: SliderParams,
    sliders: SliderState,
    magnitude_n: Float[Array, "*b n"],
    accel_inertial_m_s2: Float[Array, "*b 2"] | Float[Array, "2"] | None = None,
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
