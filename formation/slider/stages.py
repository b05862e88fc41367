"""The stages of a slider's substep, on separate arrays of any batch shape
``B`` (``()`` for one slider, ``(A,)`` for a table): written once here, and
both :mod:`formation.slider`'s entry points and :mod:`formation.world`'s
substep loop are built from them (the world adds contacts and edges between
substeps).

Promises:

* :func:`drive_of`: what the valve pattern fixes for a whole control step
  (the full-supply body wrench and thrust of every substep), computed once
  (:func:`drive_weights` per valve, then :func:`drive_sums` per substep);
* :func:`flight_substep`: the air system (:func:`formation.air.substep`:
  supply factor, draw, lift), RK4 (:func:`formation.dynamics.rk4_inertial`,
  the heading's cos/sin carried, the pose in compensated sums), and a
  grounded slider held at rest;
* :func:`kinematics_of` / :func:`state_of`: between the ``(..., 6)`` state
  (body velocities, ``formation.dynamics``) and the substep carry
  (:class:`Kinematics`: inertial velocities, carried cos/sin), once per
  control step; the heading is wrapped into ``[-pi, pi]`` there.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from formation import air as air_model
from formation import dynamics
from formation.params import SliderParams
from formation.pytree import pytree_dataclass
from formation.buffered import buffered
from formation.thrusters import actual_wrench_matrix


@pytree_dataclass
class Kinematics:
    """Pose and velocity in the form the substep loop carries (batch shape ``B``).

    Attributes:
        x, y, theta: pose, m, m, rad (the leading parts of compensated sums).
        x_lo, y_lo, theta_lo: their low-order parts.
        vx, vy: *inertial* velocity, m/s (RK4's coordinates; edges and
            contacts work in this frame too).
        r: yaw rate, rad/s.
        cos, sin: of the heading, carried (rotated by each substep's turn).
    """

    x: jnp.ndarray
    y: jnp.ndarray
    theta: jnp.ndarray
    x_lo: jnp.ndarray
    y_lo: jnp.ndarray
    theta_lo: jnp.ndarray
    vx: jnp.ndarray
    vy: jnp.ndarray
    r: jnp.ndarray
    cos: jnp.ndarray
    sin: jnp.ndarray


@pytree_dataclass
class FlightCarry:
    """What one substep hands the next, per slider (batch shape ``B``).

    Attributes:
        kin: :class:`Kinematics`.
        air: the tank (``formation.air.AirState``, opaque here).
        grounded: bool.
    """

    kin: Kinematics
    air: air_model.AirState
    grounded: jnp.ndarray


@pytree_dataclass
class Drive:
    """What the valve pattern fixes, per substep, at full supply (leading axis ``S``).

    Attributes:
        fx, fy, tau: ``(S, *B)`` body wrench, N, N, N m.
        thrust_n: ``(S, *B)`` total thrust delivered, N (drives the air draw).
    """

    fx: jnp.ndarray
    fy: jnp.ndarray
    tau: jnp.ndarray
    thrust_n: jnp.ndarray


@pytree_dataclass
class Body:
    """Constants of the rigid body over a control step (batch shape ``B``).

    Attributes:
        inv_mass: ``1/m``, 1/kg.
        inv_inertia: ``1/I``, 1/(kg m^2).
        gx, gy: external inertial acceleration (table tilt), m/s^2.
    """

    inv_mass: jnp.ndarray
    inv_inertia: jnp.ndarray
    gx: jnp.ndarray
    gy: jnp.ndarray


def kinematics_of(state: Float[Array, "*b 6"], pose_residual: Float[Array, "*b 3"]) -> Kinematics:
    """The substep carry of ``(..., 6)`` states: inertial velocities and the
    heading's cos/sin (the one trigonometry of a control step)."""
    theta, theta_lo = state[..., dynamics.THETA], pose_residual[..., 2]
    c0, s0 = jnp.cos(theta), jnp.sin(theta)
    # cos/sin of theta + theta_lo (|theta_lo| is below one ulp of theta).
    c, s = c0 - s0 * theta_lo, s0 + c0 * theta_lo
    vbx, vby = state[..., dynamics.VX], state[..., dynamics.VY]
    return Kinematics(
        x=state[..., dynamics.X],
        y=state[..., dynamics.Y],
        theta=theta,
        x_lo=pose_residual[..., 0],
        y_lo=pose_residual[..., 1],
        theta_lo=theta_lo,
        vx=c * vbx - s * vby,
        vy=s * vbx + c * vby,
        r=state[..., dynamics.R],
        cos=c,
        sin=s,
    )


def state_of(kin: Kinematics) -> tuple[Float[Array, "*b 6"], Float[Array, "*b 3"]]:
    """``(state, pose_residual)`` of a carry: body velocities (from the carried
    cos/sin), the heading wrapped into ``[-pi, pi]``."""
    theta, theta_lo = dynamics.wrap_heading(kin.theta, kin.theta_lo)
    c, s = kin.cos, kin.sin
    state = jnp.stack([kin.x, kin.y, theta, c * kin.vx + s * kin.vy, -s * kin.vx + c * kin.vy, kin.r], axis=-1)
    return state, jnp.stack([kin.x_lo, kin.y_lo, theta_lo], axis=-1)


def drive_weights(thrusters, thrust_factor=None):
    """What each valve adds when open at full supply, per control step.

    Args:
        thrusters: ``ThrusterParams`` with leaves of batch shape ``B`` (+ ``(N,)``).
        thrust_factor: optional ``(*B, N)`` multiplicative thrust noise.

    Returns:
        ``(coef, thrust_per_open_n)``: the ``(*B, 3, N)`` body wrench of each
        open valve (N, N, N m) and the ``(*B, N)`` thrust it delivers (noise
        and scale included), N.
    """
    per_open = thrusters.max_thrust_n if thrust_factor is None else thrusters.max_thrust_n * thrust_factor
    coef = actual_wrench_matrix(thrusters) * per_open[..., None, :]  # (*B, 3, N)
    return coef, per_open * thrusters.thrust_scale


def drive_sums(is_open: Float[Array, "s *b n"] | Bool[Array, "s *b n"], coef, thrust_per_open) -> Drive:
    """The :class:`Drive` of a valve pattern ``(S, *B, N)`` (bool, or open
    fractions) and :func:`drive_weights`."""
    open_f = is_open.astype(thrust_per_open.dtype)

    def open_sum(weight):
        # (S, *B): the weights of the open valves summed valve by valve, as
        # elementwise products and sums (the same sums as a matrix product, in
        # the same order; batched over (E, A), XLA CPU lowered the product to
        # copies of the whole (S, E, A, N) pattern and a library call, about a
        # third of a world control step; docs/performance.md).
        total = open_f[..., 0] * weight[..., 0]
        for k in range(1, open_f.shape[-1]):
            total = total + open_f[..., k] * weight[..., k]
        return total

    return Drive(fx=open_sum(coef[..., 0, :]), fy=open_sum(coef[..., 1, :]), tau=open_sum(coef[..., 2, :]), thrust_n=open_sum(thrust_per_open))


def drive_of(thrusters, is_open: Float[Array, "s *b n"] | Bool[Array, "s *b n"], thrust_factor=None):
    """What a control step's valve pattern fixes, once for all its substeps.

    Args:
        thrusters: ``ThrusterParams`` with leaves of batch shape ``B`` (+ ``(N,)``).
        is_open: ``(S, *B, N)`` valves after faults (bool, or open fractions).
        thrust_factor: optional ``(*B, N)`` multiplicative thrust noise.

    Returns:
        ``(drive, thrust_per_open_n)``: the :class:`Drive` (:func:`drive_sums`)
        and the ``(*B, N)`` thrust each valve delivers when open at full
        supply (noise and scale included), N.
    """
    coef, thrust_per_open = drive_weights(thrusters, thrust_factor)
    return drive_sums(is_open, coef, thrust_per_open), thrust_per_open


def body_of(params: SliderParams, accel_inertial_m_s2=None) -> Body:
    """The :class:`Body` constants of (batched) slider parameters."""
    p = params.platform
    if accel_inertial_m_s2 is None:
        gx = gy = jnp.zeros_like(p.mass_kg)
    else:
        accel = jnp.asarray(accel_inertial_m_s2, p.mass_kg.dtype)
        gx, gy = accel[..., 0], accel[..., 1]
    return Body(inv_mass=1.0 / p.mass_kg, inv_inertia=1.0 / p.inertia_kg_m2, gx=gx, gy=gy)


def _select(mask, new, old):
    return jax.tree.map(lambda n, o: jnp.where(mask, n, o), new, old)


def _rk4(dt_s, c, s, vx, vy, r, supply, fx, fy, tau, inv_mass, inv_inertia, gx, gy):
    """RK4 of a substep at its supply (:func:`formation.dynamics.rk4_inertial`)."""
    return dynamics.rk4_inertial(c, s, vx, vy, r, supply * fx, supply * fy, supply * tau, inv_mass, inv_inertia, gx, gy, dt_s)


def _air(dt_s, index, state, air, thrust_full_n):
    return air_model.substep(state, air, thrust_full_n, dt_s, index)


def flight_substep(
    params: SliderParams, body: Body, carry: FlightCarry, drive: Drive, active=None, index=None, hold: bool = True
) -> tuple[FlightCarry, jnp.ndarray, jnp.ndarray]:
    """One substep of the sliders' own physics (no contacts, no edges).

    Args:
        params: slider parameters (leaves of batch shape ``B``; only ``air`` and
            ``timing`` are read).
        body: :func:`body_of`.
        carry: the state at the substep's start.
        drive: this substep's slice of :func:`drive_of` (batch shape ``B``).
        active: optional bool ``B``; inactive (lost) sliders are frozen and
            draw no air.
        index: optional unbatched int32, the substep's index in its loop:
            under a large ``vmap`` the air step and RK4 then run into
            buffers of their own (:func:`formation.buffered.buffered`:
            the same values to float32 rounding, 1.25-1.3x at 4,096 x 4).
        hold: False leaves out the select that holds a grounded slider at
            rest: for a caller that knows no slider is grounded during its
            loop (``formation.world.plain``), where it is the identity.

    Returns:
        ``(carry, supply, used_kg)``: the state after the substep, the thrust
        scale of this substep (``formation.air``; 0 for inactive sliders) and
        the air drawn, kg.
    """
    dt = params.timing.substep_dt_s
    k = carry.kin
    new_air, air_step = buffered(functools.partial(_air, dt), index, index, carry.air, params.air, drive.thrust_n)
    supply = air_step.supply_factor
    dx, dy, dth, vx, vy, r, c, s = buffered(
        functools.partial(_rk4, dt), index,
        k.cos, k.sin, k.vx, k.vy, k.r, supply, drive.fx, drive.fy, drive.tau,
        body.inv_mass, body.inv_inertia, body.gx, body.gy,
    )  # fmt: skip
    x, x_lo = dynamics.compensated_add(k.x, k.x_lo, dx)
    y, y_lo = dynamics.compensated_add(k.y, k.y_lo, dy)
    theta, theta_lo = dynamics.compensated_add(k.theta, k.theta_lo, dth)
    moved = Kinematics(x=x, y=y, theta=theta, x_lo=x_lo, y_lo=y_lo, theta_lo=theta_lo, vx=vx, vy=vy, r=r, cos=c, sin=s)
    # A grounded slider rests on the table: friction stops it (docs/model.md).
    kin = moved
    if hold:
        zero = jnp.zeros_like(k.vx)
        kin = _select(carry.grounded, k.replace(vx=zero, vy=zero, r=zero), moved)
    grounded = carry.grounded | ~air_step.lifted
    used = air_step.used_kg
    if active is not None:
        kin = _select(active, kin, k)
        new_air = _select(active, new_air, carry.air)
        grounded = jnp.where(active, grounded, carry.grounded)
        used = jnp.where(active, used, 0.0)
        supply = jnp.where(active, supply, 0.0)
    return FlightCarry(kin=kin, air=new_air, grounded=grounded), supply, used
