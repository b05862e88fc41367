"""The per-substep drive of a repeating valve pattern (first period's rows,
repeated) against the whole pattern's sums: the same bits."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation import pwm
from formation import slider as slider_model
from formation.world import default_world_params, valves


@pytest.mark.slow  # compiles the two branches of the drive under vmap
def test_period_drive_is_the_pattern_drive_bit_for_bit():
    """:func:`valves.whole_drive` of a :class:`valves.ValvePattern`
    equals :func:`formation.slider.drive_sums` of its whole pattern, every
    leaf bit for bit, when the batch's patterns repeat (the period's rows
    repeated) and when one does not (the whole pattern's sums for all)."""
    params = default_world_params(4)
    timing, th = params.slider.timing, params.slider.thrusters
    rng = np.random.default_rng(3)
    e, a, n = 6, params.n_agents, params.n_thrusters
    magnitude = jnp.asarray(rng.uniform(-0.1, 1.1, (e, a, n)) * np.asarray(th.max_thrust_n), jnp.float32)
    pattern = jax.vmap(lambda m: pwm.control_pattern(m, th.max_thrust_n, timing))(magnitude)
    coef = jnp.asarray(rng.normal(0.0, 1.0, (e, a, 3, n)), jnp.float32)
    thrust = jnp.asarray(rng.uniform(0.5, 1.5, (e, a, n)), jnp.float32)

    def drive(is_open, periodic, c, t):
        return valves.whole_drive(valves.ValvePattern(is_open=is_open, periodic=periodic), c, t, params)

    expected = jax.vmap(slider_model.drive_sums)(pattern, coef, thrust)
    for periodic in (np.ones(e, bool), np.arange(e) != 2):
        got = jax.jit(jax.vmap(drive))(pattern, jnp.asarray(periodic), coef, thrust)
        for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(expected)):
            assert x.shape == y.shape
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
