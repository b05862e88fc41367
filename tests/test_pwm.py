"""PWM: the average thrust over a period matches the command to the quantum."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import pytest

from formation import pwm
from formation.params import Timing

TMAX = 0.7


def _average_over_period(cmd, timing):
    on = pwm.on_substeps(jnp.asarray(cmd), jnp.full(np.shape(cmd), TMAX), timing)
    pattern = np.stack([np.asarray(pwm.valve_open(on, j, timing)) for j in range(timing.substeps_per_period)])
    return pattern.mean(axis=0) * TMAX, pattern


def test_average_matches_command_to_quantum():
    timing = Timing()
    cmd = np.random.default_rng(0).uniform(0, TMAX, 1000)
    avg, _ = _average_over_period(cmd, timing)
    quantum_n = TMAX * timing.min_on_time_s / timing.pwm_period_s  # 0.07 N
    assert np.max(np.abs(avg - cmd)) <= quantum_n / 2 + 1e-12


def test_opening_starts_at_period_start_and_is_contiguous():
    _, pattern = _average_over_period(np.array([0.0, 0.21, 0.7]), Timing())
    np.testing.assert_array_equal(pattern[:, 0], 0)
    np.testing.assert_array_equal(pattern[:, 1], [1, 1, 1, 0, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(pattern[:, 2], 1)


def test_command_is_clipped_and_nan_is_off():
    on = pwm.on_substeps(jnp.array([-1.0, 5.0, jnp.nan]), jnp.full(3, TMAX), Timing())
    np.testing.assert_array_equal(np.asarray(on), [0, 10, 0])


@pytest.mark.parametrize("duty_steps, expected", [(1, 0), (2, 3), (3, 3), (5, 5)])
def test_minimum_on_time_longer_than_substep(duty_steps, expected):
    # 30 ms minimum on-time on a 10 ms grid: 10 ms rounds to off, 20 ms up to 30 ms.
    timing = Timing(min_on_time_s=0.03)
    on = pwm.on_substeps(jnp.array([duty_steps / 10 * TMAX]), jnp.array([TMAX]), timing)
    assert int(on[0]) == expected


def test_faults():
    open_ = jnp.array([True, True, False, False])
    closed = jnp.array([True, False, True, False])
    stuck = jnp.array([False, False, True, True])
    np.testing.assert_array_equal(np.asarray(pwm.apply_faults(open_, closed, stuck)), [False, True, True, True])


def test_timing_validation():
    with pytest.raises(ValueError, match="whole multiple"):
        Timing(control_dt_s=0.505)
    with pytest.raises(ValueError, match="positive"):
        Timing(substep_dt_s=0.0)


def test_average_actuation_is_the_duty_in_every_substep():
    timing = Timing(actuation="average")
    cmd = jnp.array([-0.1, 0.0, 0.21, 0.7, 3.0, jnp.nan])
    pattern = pwm.control_pattern(cmd, jnp.full(6, TMAX), timing)
    assert pattern.shape == (timing.substeps_per_control, 6) and pattern.dtype == cmd.dtype
    np.testing.assert_allclose(np.asarray(pattern), np.broadcast_to([0.0, 0.0, 0.3, 1.0, 1.0, 0.0], (50, 6)), rtol=1e-15)


def test_pwm_control_pattern_repeats_the_period():
    timing = Timing()
    pattern = np.asarray(pwm.control_pattern(jnp.array([0.21, 0.7]), jnp.full(2, TMAX), timing))
    assert pattern.dtype == bool and pattern.shape == (50, 2)
    np.testing.assert_array_equal(pattern[:, 0], np.tile([1, 1, 1, 0, 0, 0, 0, 0, 0, 0], 5))
    np.testing.assert_array_equal(pattern[:, 1], 1)


def test_faults_on_open_fractions():
    frac = jnp.array([0.3, 0.3, 0.3, 0.3])
    closed = jnp.array([True, False, True, False])
    stuck = jnp.array([False, False, True, True])
    np.testing.assert_array_equal(np.asarray(pwm.apply_faults(frac, closed, stuck)), [0.0, 0.3, 1.0, 1.0])


def test_actuation_mode_is_validated():
    with pytest.raises(ValueError, match="actuation"):
        Timing(actuation="smooth")
