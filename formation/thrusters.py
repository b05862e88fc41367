"""Thruster geometry: the wrench matrix and the paper's directed motions.

Conventions (DESIGN errata 2 and 3, ``docs/model.md``): ``beta_k`` is the
direction the nozzle points, so thruster ``k`` firing with thrust ``T_k`` pushes
the slider with ``F_k = -T_k (cos beta_k, sin beta_k)`` in the body frame, and
its torque about the centre of mass is ``r_x F_y - r_y F_x
= T_k (r_y cos beta_k - r_x sin beta_k)``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from formation.params import ThrusterParams

#: The paper's "Thrust activation logic" table (Sec. "Actuation Mechanism"),
#: thrusters numbered from 1 as in the paper.
DIRECTED_MOTIONS: dict[str, tuple[int, ...]] = {
    "forward": (3, 5),
    "backward": (1, 7),
    "left": (2, 4),
    "right": (6, 8),
    "clockwise": (1, 4, 5, 8),
    "counter_clockwise": (2, 3, 6, 7),
}
#: Motion names in a fixed order; discrete actions index this tuple, and the
#: action ``len(MOTION_NAMES)`` (= 6) is "all thrusters off".
MOTION_NAMES: tuple[str, ...] = tuple(DIRECTED_MOTIONS)
#: The directed-motion index that fires nothing (one past the named motions).
NO_MOTION: int = len(MOTION_NAMES)


def wrench_matrix(position_m: jnp.ndarray, nozzle_angle_rad: jnp.ndarray) -> jnp.ndarray:
    """Body-frame wrench per unit thrust of each thruster.

    Args:
        position_m: ``(..., N, 2)`` nozzle positions, m.
        nozzle_angle_rad: ``(..., N)`` exhaust directions, rad.

    Returns:
        ``(..., 3, N)`` matrix ``A`` with ``(f_x, f_y, tau) = A @ T`` for thrusts
        ``T`` in N (rows in N, N, N m).
    """
    c = jnp.cos(nozzle_angle_rad)
    s = jnp.sin(nozzle_angle_rad)
    rx = position_m[..., 0]
    ry = position_m[..., 1]
    return jnp.stack([-c, -s, ry * c - rx * s], axis=-2)


def nominal_wrench_matrix(thrusters: ThrusterParams) -> jnp.ndarray:
    """``(3, N)`` wrench matrix of the nominal layout (what an allocator uses)."""
    return wrench_matrix(thrusters.position_m, thrusters.nozzle_angle_rad)


def actual_wrench_matrix(thrusters: ThrusterParams) -> jnp.ndarray:
    """``(3, N)`` wrench per unit *nominal* thrust of the real hardware.

    Includes the misalignment of each nozzle, its thrust-magnitude error and the
    centre-of-mass offset (torque arms are measured from the real centre of
    mass, ``position_m - com_offset_m``), so ``actual_wrench_matrix(t) @ T`` is
    the wrench about the centre of mass that commanded thrusts ``T`` really
    produce at full supply pressure.
    """
    arm_m = thrusters.position_m - thrusters.com_offset_m[..., None, :]
    a = wrench_matrix(arm_m, thrusters.nozzle_angle_rad + thrusters.misalignment_rad)
    return a * thrusters.thrust_scale[..., None, :]


def motion_masks(n_thrusters: int = 8) -> np.ndarray:
    """``(7, N)`` 0/1 table: row ``i`` opens the thrusters of ``MOTION_NAMES[i]``;
    the last row (index 6) is all off. Needs the paper's numbering (N >= 8)."""
    if n_thrusters < 8:
        raise ValueError(f"the directed-motion table names thrusters 1..8; layout has {n_thrusters}")
    table = np.zeros((len(MOTION_NAMES) + 1, n_thrusters), np.float64)
    for i, name in enumerate(MOTION_NAMES):
        for k in DIRECTED_MOTIONS[name]:
            table[i, k - 1] = 1.0
    return table


def directed_motion_command(motion: jnp.ndarray, thrusters: ThrusterParams) -> jnp.ndarray:
    """Per-thruster magnitude command of a directed motion (the paper's RC mode).

    Args:
        motion: integer index into ``MOTION_NAMES``; ``6`` means no motion.
        thrusters: the layout (its ``max_thrust_n`` is used).

    Returns:
        ``(N,)`` thrust magnitudes, N: the motion's thrusters fully open.
    """
    table = jnp.asarray(motion_masks(thrusters.count), thrusters.max_thrust_n.dtype)
    return table[motion] * thrusters.max_thrust_n
