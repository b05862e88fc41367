"""The two bare kernels ``benchmarks/bench_world.py`` times beside the world:
RK4 of the slider's rigid-body equations on six separate ``(n,)`` arrays
(structure of arrays, inertial velocities), a constant body wrench.

* :func:`kernel_a`: cos/sin of the heading at every RK4 stage;
* :func:`kernel_b`, the ceiling: the heading's cos/sin carried and rotated by
  each stage's small angle (:func:`_rot`, a 5th-order series, exact to
  float32), recomputed from the heading once per control step.

Both take ``z`` (x, y, heading, vx, vy, yaw rate) and ``w`` (fx, fy, tau) and
fly ``n_steps`` control steps of :data:`SUBSTEPS` substeps of :data:`DT_S`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from formation.params import PAPER_INERTIA_KG_M2, PAPER_MASS_KG

#: Substeps per control step and the substep, s (DESIGN.md: 0.5 s control
#: step, 10 ms RK4 substeps).
SUBSTEPS = 50
DT_S = 0.01
#: The Slider's mass, kg, and yaw inertia, kg m^2: the model's own defaults
#: (the paper's system parameters, ``formation.params``).
MASS_KG, INERTIA_KG_M2 = PAPER_MASS_KG, PAPER_INERTIA_KG_M2


def kernel_a(z, w, n_steps):
    """RK4, six (n,) arrays, cos/sin at every stage."""
    fx, fy, tau = w
    inv_m, alpha = 1.0 / MASS_KG, tau / INERTIA_KG_M2
    h, sixth = 0.5 * DT_S, DT_S / 6.0

    def f(th, vx, vy, r):
        c, s = jnp.cos(th), jnp.sin(th)
        return vx, vy, r, (c * fx - s * fy) * inv_m, (s * fx + c * fy) * inv_m, alpha

    def sub(z, _):
        k1 = f(*z[2:])
        z2 = [zi + h * ki for zi, ki in zip(z, k1)]
        k2 = f(*z2[2:])
        z3 = [zi + h * ki for zi, ki in zip(z, k2)]
        k3 = f(*z3[2:])
        z4 = [zi + DT_S * ki for zi, ki in zip(z, k3)]
        k4 = f(*z4[2:])
        return tuple(zi + sixth * (a + 2 * b + 2 * c + d) for zi, a, b, c, d in zip(z, k1, k2, k3, k4)), None

    return jax.lax.scan(sub, z, None, length=SUBSTEPS * n_steps)[0]


def _rot(phi):
    p2 = phi * phi
    return 1.0 - p2 * (0.5 - p2 * (1.0 / 24.0)), phi * (1.0 - p2 * (1.0 / 6.0 - p2 * (1.0 / 120.0)))


def kernel_b(z, w, n_steps):
    """RK4, six (n,) arrays, heading cos/sin carried and rotated by series,
    recomputed once per control step: the ceiling."""
    fx, fy, tau = w
    inv_m, alpha = 1.0 / MASS_KG, tau / INERTIA_KG_M2
    h, sixth = 0.5 * DT_S, DT_S / 6.0

    def acc(c, s):
        return (c * fx - s * fy) * inv_m, (s * fx + c * fy) * inv_m

    def sub(carry, _):
        x, y, th, vx, vy, r, c, s = carry
        r2 = r + h * alpha
        r4 = r + DT_S * alpha
        stages = []
        for phi in (h * r, h * r2, DT_S * r2):
            dc, ds = _rot(phi)
            stages.append((c * dc - s * ds, s * dc + c * ds))
        a1 = acc(c, s)
        a2 = acc(*stages[0])
        a3 = acc(*stages[1])
        a4 = acc(*stages[2])
        v2 = (vx + h * a1[0], vy + h * a1[1])
        v3 = (vx + h * a2[0], vy + h * a2[1])
        v4 = (vx + DT_S * a3[0], vy + DT_S * a3[1])
        dth = sixth * (r + 4.0 * r2 + r4)
        dc, ds = _rot(dth)
        return (
            x + sixth * (vx + 2 * v2[0] + 2 * v3[0] + v4[0]),
            y + sixth * (vy + 2 * v2[1] + 2 * v3[1] + v4[1]),
            th + dth,
            vx + sixth * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0]),
            vy + sixth * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1]),
            r4,
            c * dc - s * ds,
            s * dc + c * ds,
        ), None

    def control(z, _):
        c, s = jnp.cos(z[2]), jnp.sin(z[2])
        out = jax.lax.scan(sub, (*z, c, s), None, length=SUBSTEPS)[0]
        return out[:6], None

    return jax.lax.scan(control, z, None, length=n_steps)[0]
