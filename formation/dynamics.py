"""The Slider's planar rigid-body dynamics and its RK4 propagator.

State ``s = [x, y, theta, v_x, v_y, r]`` (paper, Eq. "Dynamic_model"): position
in the inertial table frame (m, origin at a table corner), heading from X to X_B
(rad), velocities in the **body** frame (m/s, rad/s). The body wrench
``(f_x, f_y, tau)`` (N, N, N m) is held constant over a substep.

Beyond the paper, an inertial-frame acceleration ``accel_inertial_m_s2`` enters
the translational equation: a tilted table's residual gravity
(``docs/world.md``). Zero reproduces the paper exactly.

Written for one slider; ``jax.vmap`` it over agents and environments.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

STATE_DIM = 6
X, Y, THETA, VX, VY, R = range(STATE_DIM)


def derivative(
    state: jnp.ndarray,
    wrench_body: jnp.ndarray,
    mass_kg: jnp.ndarray,
    inertia_kg_m2: jnp.ndarray,
    accel_inertial_m_s2: jnp.ndarray | None = None,
) -> jnp.ndarray:
    """Time derivative of the state (paper, Eq. "Dynamic_model").

    Args:
        state: ``(6,)`` ``[x, y, theta, v_x, v_y, r]``.
        wrench_body: ``(3,)`` ``[f_x, f_y, tau]`` in the body frame.
        mass_kg: mass.
        inertia_kg_m2: yaw inertia.
        accel_inertial_m_s2: optional ``(2,)`` external acceleration in the
            inertial frame (residual gravity of a tilted table).

    Returns:
        ``(6,)`` derivative.
    """
    theta, vx, vy, r = state[THETA], state[VX], state[VY], state[R]
    c, s = jnp.cos(theta), jnp.sin(theta)
    ax = wrench_body[0] / mass_kg
    ay = wrench_body[1] / mass_kg
    if accel_inertial_m_s2 is not None:
        # Rotate the inertial acceleration into the body frame: R(theta)^T a.
        ax = ax + c * accel_inertial_m_s2[0] + s * accel_inertial_m_s2[1]
        ay = ay - s * accel_inertial_m_s2[0] + c * accel_inertial_m_s2[1]
    return jnp.stack(
        [
            vx * c - vy * s,
            vx * s + vy * c,
            r,
            r * vy + ax,
            -r * vx + ay,
            wrench_body[2] / inertia_kg_m2,
        ]
    )


def _inertial_derivative(z, wrench_body, mass_kg, inertia_kg_m2, accel_inertial_m_s2):
    """The same equations in inertial-velocity coordinates ``[x, y, theta, V_x, V_y, r]``."""
    c, s = jnp.cos(z[THETA]), jnp.sin(z[THETA])
    ax = (c * wrench_body[0] - s * wrench_body[1]) / mass_kg
    ay = (s * wrench_body[0] + c * wrench_body[1]) / mass_kg
    if accel_inertial_m_s2 is not None:
        ax = ax + accel_inertial_m_s2[0]
        ay = ay + accel_inertial_m_s2[1]
    return jnp.stack([z[VX], z[VY], z[R], ax, ay, wrench_body[2] / inertia_kg_m2])


def rk4_step(
    state: jnp.ndarray,
    wrench_body: jnp.ndarray,
    mass_kg: jnp.ndarray,
    inertia_kg_m2: jnp.ndarray,
    dt_s: float,
    accel_inertial_m_s2: jnp.ndarray | None = None,
) -> jnp.ndarray:
    """One classical fourth-order Runge-Kutta step with the wrench held constant.

    The paper's ODE is integrated in the equivalent inertial-velocity
    coordinates (the body velocities are rotated out before the step and back
    after it). Both forms are the same ODE; this one makes RK4 exact for free
    motion, so linear momentum and spin are conserved to rounding instead of
    drifting with the truncation error of the rotating body frame
    (``docs/model.md``, "Integrator").

    Args:
        state: ``(6,)`` state ``[x, y, theta, v_x, v_y, r]`` (body velocities).
        wrench_body: ``(3,)`` body wrench, constant over the step.
        mass_kg: mass.
        inertia_kg_m2: yaw inertia.
        dt_s: step, s (the paper's propagation step is 0.01 s).
        accel_inertial_m_s2: optional ``(2,)`` inertial acceleration.

    Returns:
        ``(6,)`` state after ``dt_s``.
    """

    def f(z):
        return _inertial_derivative(z, wrench_body, mass_kg, inertia_kg_m2, accel_inertial_m_s2)

    z = state.at[VX:R].set(inertial_velocity(state))
    k1 = f(z)
    k2 = f(z + 0.5 * dt_s * k1)
    k3 = f(z + 0.5 * dt_s * k2)
    k4 = f(z + dt_s * k3)
    z = z + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return z.at[VX:R].set(body_velocity(z[THETA], z[VX:R]))


def inertial_velocity(state: jnp.ndarray) -> jnp.ndarray:
    """``(..., 2)`` velocity in the inertial frame, m/s."""
    c, s = jnp.cos(state[..., THETA]), jnp.sin(state[..., THETA])
    vx, vy = state[..., VX], state[..., VY]
    return jnp.stack([vx * c - vy * s, vx * s + vy * c], axis=-1)


def body_velocity(theta: jnp.ndarray, v_inertial: jnp.ndarray) -> jnp.ndarray:
    """``(..., 2)`` body-frame components of an inertial velocity ``(..., 2)``."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack(
        [c * v_inertial[..., 0] + s * v_inertial[..., 1], -s * v_inertial[..., 0] + c * v_inertial[..., 1]],
        axis=-1,
    )


# --- Structure-of-arrays form, shared by formation.slider and formation.world ---
#
# The world's substep loop (and the slider's control step) integrate the same
# ODE as rk4_step, but on separate arrays of any batch shape (``()`` for one
# slider, ``(A,)`` for a table), in inertial-velocity coordinates, with the
# heading's cos/sin *carried* instead of evaluated at every RK4 stage: each
# stage's heading differs from the substep's start by a small angle
# (``|r| dt / 2`` or ``|r| dt``, 5e-3 rad at 1 rad/s), and rotating the carried
# (cos, sin) by it through a short series is exact to float32 (and float64) for
# the yaw rates a slider reaches. XLA's CPU cos/sin cost more than the rest of
# the substep together (``docs/performance.md``), and more for larger angles.


def small_rotation(phi):
    """``(cos phi, sin phi)`` of a small angle by the 5th-order series.

    Truncation error below ``phi^6 / 720`` (cos) and ``phi^7 / 5040`` (sin):
    under float32's rounding (6e-8) for ``|phi| < 0.25`` rad, i.e. yaw rates
    below 25 rad/s at the paper's 10 ms substep; under float64's for
    ``|phi| < 0.01`` (1 rad/s).
    """
    p2 = phi * phi
    return 1.0 - p2 * (0.5 - p2 * (1.0 / 24.0)), phi * (1.0 - p2 * (1.0 / 6.0 - p2 * (1.0 / 120.0)))


def rotate(c, s, dc, ds):
    """``(cos, sin)`` of the sum of two angles given by their cos/sin."""
    return c * dc - s * ds, s * dc + c * ds


def rk4_inertial(c, s, vx, vy, r, fx, fy, tau, inv_mass, inv_inertia, gx, gy, dt_s):
    """One classical RK4 step of the paper's ODE in inertial-velocity coordinates.

    The same step as :func:`rk4_step` (same stages, same wrench held constant),
    on separate arrays of one batch shape, with the heading entering only
    through its carried ``(c, s) = (cos theta, sin theta)``.

    Args:
        c, s: cos and sin of the heading at the step's start.
        vx, vy: inertial velocity, m/s.
        r: yaw rate, rad/s.
        fx, fy, tau: body wrench, N, N, N m.
        inv_mass, inv_inertia: ``1/m`` (1/kg), ``1/I`` (1/(kg m^2)).
        gx, gy: external inertial acceleration (tilt), m/s^2.
        dt_s: step, s.

    Returns:
        ``(dx, dy, dtheta, vx, vy, r, c, s)``: the position and heading
        *increments* (for the caller's compensated sums), the new velocities and
        yaw rate, and cos/sin of the new heading (the start rotated by
        ``dtheta``).
    """
    half = 0.5 * dt_s
    sixth = dt_s / 6.0
    alpha = tau * inv_inertia
    r2 = r + half * alpha  # yaw rate at stages 2 and 3
    r4 = r + dt_s * alpha
    # Stage k's inertial acceleration is R(theta) R(phi_k) F / m + g, with the
    # stage headings theta + phi_k, phi = 0, r dt/2, r2 dt/2, r2 dt. RK4's
    # weighted sums of the four therefore rotate the body force once, by
    # R(theta) times the same weights' sum of R(phi_k): for the new velocity
    # weights (1, 2, 2, 1)/6 of a_1..a_4, for the displacement
    # dt^2/6 (a_1 + a_2 + a_3) (the stage velocities v + dt/2 a_1, v + dt/2
    # a_2, v + dt a_3 in (v + 2 v_2 + 2 v_3 + v_4)/6). The same step as the
    # stage-by-stage form, reassociated (to rounding), and each output's
    # expression far shorter.
    c2, s2 = small_rotation(half * r)
    c3, s3 = small_rotation(half * r2)
    c4, s4 = small_rotation(dt_s * r2)
    cv, sv = (1.0 + 2.0 * (c2 + c3) + c4) * (1.0 / 6.0), (2.0 * (s2 + s3) + s4) * (1.0 / 6.0)
    cd, sd = 1.0 + c2 + c3, s2 + s3
    bvx, bvy = (cv * fx - sv * fy) * inv_mass, (sv * fx + cv * fy) * inv_mass
    bdx, bdy = (cd * fx - sd * fy) * inv_mass, (sd * fx + cd * fy) * inv_mass
    nvx = vx + dt_s * ((c * bvx - s * bvy) + gx)
    nvy = vy + dt_s * ((s * bvx + c * bvy) + gy)
    dd = dt_s * sixth
    dx = dt_s * vx + dd * ((c * bdx - s * bdy) + 3.0 * gx)
    dy = dt_s * vy + dd * ((s * bdx + c * bdy) + 3.0 * gy)
    dtheta = sixth * (r + 4.0 * r2 + r4)
    nc, ns = rotate(c, s, *small_rotation(dtheta))
    # Hold |(cos, sin)| at 1: the rounding of a constant rotation is the same
    # every substep, so its norm error would grow linearly (one Newton step of
    # 1/sqrt on a value within ulps of 1).
    norm = 1.5 - 0.5 * (nc * nc + ns * ns)
    nc, ns = nc * norm, ns * norm
    return dx, dy, dtheta, nvx, nvy, r4, nc, ns


def compensated_add(hi, lo, increment):
    """Add ``increment`` to the value ``hi + lo`` carried as a compensated pair.

    A substep moves a slider by about 1e-3 m and turns it by about 1e-2 rad,
    near float32's resolution of a coordinate of a few metres or radians
    (2.4e-7): plain sums walk by half an ulp per substep, 0.6 mm per minute and
    0.09 rad over a 7-minute spin (``docs/model.md``, "Precision"). ``lo``
    keeps what ``hi`` cannot hold (Fast2Sum), so the pair is exact to the
    increment's own rounding.

    Returns:
        ``(hi, lo)`` after the addition.
    """
    y = increment + lo
    t = hi + y
    return t, y - (t - hi)


def wrap_heading(hi, lo):
    """Wrap a compensated heading ``hi + lo`` into about ``[-pi, pi]``.

    Whole turns are removed with ``2 pi`` split into its nearest value of the
    dtype and the remainder (which goes into ``lo``), so one wrap loses nothing
    for ``|hi| < 4 pi`` (the subtraction is then exact by Sterbenz's lemma);
    callers wrap once per control step, so that holds below 12 rad/s.
    """
    two_pi_hi = 2.0 * math.pi
    two_pi_lo = 0.0
    if hi.dtype == jnp.float32:
        two_pi_hi = float(np.float32(two_pi_hi))
        two_pi_lo = 2.0 * math.pi - two_pi_hi
    k = jnp.round(hi * (1.0 / two_pi_hi))  # whole turns (0 inside [-pi, pi])
    return hi - k * two_pi_hi, lo - k * two_pi_lo
