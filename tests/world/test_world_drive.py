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
    leaf bit for bit, when the batch's patterns repeat (the period's rows,
    built from the command valve by valve, repeated) and when one does not
    (the whole pattern's sums for all), and for a plain pattern; with a
    stuck-open and a stuck-closed valve whose faults began before the step."""
    params = default_world_params(4)
    timing, th = params.slider.timing, params.slider.thrusters
    stuck_open = np.zeros((params.n_agents, params.n_thrusters), bool)
    stuck_closed = stuck_open.copy()
    stuck_open[1, 2], stuck_closed[2, 5] = True, True
    th = th.replace(stuck_open=jnp.asarray(stuck_open), stuck_closed=jnp.asarray(stuck_closed), fault_start_s=jnp.zeros_like(th.fault_start_s))
    params = params.replace(slider=params.slider.replace(thrusters=th))
    rng = np.random.default_rng(3)
    e, a, n = 6, params.n_agents, params.n_thrusters
    time_s = jnp.float32(1.0)
    magnitude = jnp.asarray(rng.uniform(-0.1, 1.1, (e, a, n)) * np.asarray(th.max_thrust_n), jnp.float32)
    command = jax.vmap(lambda m: pwm.control_command(m, th.max_thrust_n, timing))(magnitude)
    begun = pwm.faults_begun(th.fault_start_s, time_s, timing)
    pattern = jax.vmap(lambda m: pwm.apply_faults(pwm.control_pattern(m, th.max_thrust_n, timing), th.stuck_closed, th.stuck_open, begun))(magnitude)
    assert bool(pattern[:, :, 1, 2].all()) and not bool(pattern[:, :, 2, 5].any())
    coef = jnp.asarray(rng.normal(0.0, 1.0, (e, a, 3, n)), jnp.float32)
    thrust = jnp.asarray(rng.uniform(0.5, 1.5, (e, a, n)), jnp.float32)

    def drive(is_open, periodic, cmd, c, t):
        return valves.whole_drive(valves.ValvePattern(is_open=is_open, periodic=periodic, command=cmd, time_s=time_s), c, t, params)

    expected = jax.vmap(slider_model.drive_sums)(pattern, coef, thrust)
    # A plain pattern (a command delay's): its sums, laid out substep-major
    # under vmap, the same bits.
    plain = jax.jit(jax.vmap(lambda p, c, t: valves.whole_drive(p, c, t, params)))(pattern, coef, thrust)
    for x, y in zip(jax.tree.leaves(plain), jax.tree.leaves(expected)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # Table 2 with a fault that begins inside the step (a valve stuck open
    # from substep 23 on): its pattern does not repeat, so the batch takes
    # the whole pattern's sums, for every table.
    shut = np.argwhere(~np.asarray(pattern[2, 23:]).all(axis=0))[0]  # a valve shut at some point after
    faulted = pattern.at[2, 23:, shut[0], shut[1]].set(True)
    cases = [(pattern, np.ones(e, bool)), (faulted, np.arange(e) != 2)]
    for is_open, periodic in cases:
        want = jax.vmap(slider_model.drive_sums)(is_open, coef, thrust)
        got = jax.jit(jax.vmap(drive))(is_open, jnp.asarray(periodic), command, coef, thrust)
        # Derivatives go through the plain call: its values under vmap too.
        tangent = jax.tree.map(jnp.zeros_like, coef)
        primal, _ = jax.jit(jax.vmap(lambda *a: jax.jvp(lambda c: drive(*a[:3], c, a[4]), (a[3],), (a[5],))))(
            is_open, jnp.asarray(periodic), command, coef, thrust, tangent
        )
        for x, y, z in zip(jax.tree.leaves(got), jax.tree.leaves(primal), jax.tree.leaves(want)):
            assert x.shape == z.shape
            np.testing.assert_array_equal(np.asarray(x), np.asarray(z))
            np.testing.assert_array_equal(np.asarray(y), np.asarray(z))
