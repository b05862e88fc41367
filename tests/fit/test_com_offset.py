"""The centre-of-mass offset moves the torque arms (formation.thrusters)."""

import jax.numpy as jnp
import numpy as np

from formation.params import paper_thrusters, thrusters_from_layout
from formation.thrusters import actual_wrench_matrix, nominal_wrench_matrix

WRENCH_TOL = 1e-12  # float64 arithmetic on a few products


def test_offset_changes_the_torque_arm_by_hand():
    # A nozzle at (0, 0.2) m pointing along +X pushes along -X; about a centre of
    # mass at (0, 0.05) m its arm is 0.15 m, so the torque is +0.15 N m per N.
    th = thrusters_from_layout([[0.0, 0.2]], [0.0], 1.0, dtype=jnp.float64)
    th = th.replace(com_offset_m=jnp.array([0.0, 0.05]))
    np.testing.assert_allclose(np.asarray(actual_wrench_matrix(th))[:, 0], [-1.0, 0.0, 0.15], atol=WRENCH_TOL)


def test_zero_offset_is_the_nominal_matrix_and_forces_do_not_change():
    th = paper_thrusters(jnp.float64)
    np.testing.assert_allclose(np.asarray(actual_wrench_matrix(th)), np.asarray(nominal_wrench_matrix(th)), atol=WRENCH_TOL)
    moved = th.replace(com_offset_m=jnp.array([0.01, -0.02]))
    a0, a1 = np.asarray(actual_wrench_matrix(th)), np.asarray(actual_wrench_matrix(moved))
    np.testing.assert_allclose(a1[:2], a0[:2], atol=WRENCH_TOL)
    # tau = r x F: moving the reference point by c changes it by -(c x F).
    c = np.array([0.01, -0.02])
    np.testing.assert_allclose(a1[2], a0[2] - (c[0] * a0[1] - c[1] * a0[0]), atol=WRENCH_TOL)
