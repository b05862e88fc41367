"""``formation fit`` on logs the simulator flew with perturbed hardware (issue 16).

One 28 s identification flight (seed 1: mass +0.1 %, inertia +9 %, thrust scales
within 7 % of nominal), recorded clean and with the sensing noise of
docs/world.md; the fits without air parameters share one compiled solver
(the parameter set is a mask over ``formation.fit.solve.ALL_NAMES``), the air fit has its own.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation.cli import main
from formation.fit import Prior, fit, get, read_log, set_many, write_log
from formation.fit import model, synthetic
from formation.params import default_params
from formation.scenario import load

CLEAN_REL_TOL = 0.01  # issue 16: within 1 % without measurement noise
NOISY_REL_TOL = 0.03  # issue 16: within 3 % with 5 mm / 0.01 rad noise
COVER_SIGMAS = 3.0  # the reported 1-sigma covers the truth: |error| < 3 sigma
COM_TOL_M = 1e-6  # noise-free: the offset to a micrometre
PREDICT_TOL_M = 1e-9  # the fit's model vs the world's fused substep (reordered arithmetic)
WEIGHED_MASS_STD_KG = 0.002  # a lab scale
POSITION_STD_M, YAW_STD_RAD = 0.005, 0.01
FLIGHT_STEPS = 56  # 28 s

BASE = default_params(jnp.float64)
TRUTH = synthetic.perturbed(BASE, seed=1)
COMMANDS = synthetic.identification(BASE, FLIGHT_STEPS, seed=1)
NAMES = ("mass", "inertia", "thrust_scale")


@pytest.fixture(scope="module")
def clean_log():
    return synthetic.synthesize(TRUTH, COMMANDS, seed=1)


@pytest.fixture(scope="module")
def noisy_log():
    return synthetic.synthesize(TRUTH, COMMANDS, position_std_m=POSITION_STD_M, yaw_std_rad=YAW_STD_RAD, seed=1)


def _weighed():
    return (Prior("mass", float(TRUTH.platform.mass_kg), WEIGHED_MASS_STD_KG),)


def _errors(result, names):
    out = {}
    for n in names:
        truth = np.asarray(get(TRUTH, n))
        out[n] = ((result.estimate[n] - truth) / truth, (result.estimate[n] - truth) / result.std[n])
    return out


def test_the_perturbation_is_large_enough_to_matter():
    # Otherwise recovering "within 1 %" would say nothing.
    assert abs(float(TRUTH.platform.inertia_kg_m2) / float(BASE.platform.inertia_kg_m2) - 1) > 0.05
    assert np.max(np.abs(np.asarray(TRUTH.thrusters.thrust_scale) - 1)) > 0.04


def test_prediction_is_the_simulator(clean_log):
    # One segment over the whole flight from the true start reproduces the log.
    seg = model.segments(clean_log, clean_log.n_samples, TRUTH)
    pred = model.predict(TRUTH, jnp.asarray(synthetic.START_STATE), seg.valves[0], seg.dt_s[0], seg.supply[0])
    np.testing.assert_allclose(np.asarray(pred), np.asarray(seg.pose[0]), atol=PREDICT_TOL_M)


def test_noise_free_recovery_within_1_percent(clean_log):
    result = fit(clean_log, BASE, NAMES, priors=_weighed())
    assert result.converged
    for n, (rel, _) in _errors(result, NAMES).items():
        assert np.all(np.abs(rel) < CLEAN_REL_TOL), (n, rel)


def test_noisy_recovery_within_3_percent_and_covered(noisy_log):
    result = fit(noisy_log, BASE, NAMES, priors=_weighed())
    assert result.converged
    # The noise model is right, so the residual variance is about 1.
    assert 0.9 < result.residual_variance < 1.1
    for n, (rel, z) in _errors(result, NAMES).items():
        assert np.all(np.abs(rel) < NOISY_REL_TOL), (n, rel)
        assert np.all(np.abs(z) < COVER_SIGMAS), (n, z)


# Slow tier (with the air fit below): more fits of the same log; the noise-free
# and noisy recoveries and the CLI fit stay in the quick tier.
@pytest.mark.slow
def test_mass_and_inertia_with_calibrated_thrusters(noisy_log):
    # Thrust scales known (a thrust stand): mass and inertia from the log alone.
    start = TRUTH.replace(platform=BASE.platform)
    result = fit(noisy_log, start, ("mass", "inertia"))
    for n, (rel, z) in _errors(result, ("mass", "inertia")).items():
        assert abs(float(rel)) < NOISY_REL_TOL, (n, rel)
        assert abs(float(z)) < COVER_SIGMAS, (n, z)


@pytest.mark.slow
def test_air_parameters_from_the_tank_pressure(clean_log):
    # Everything else known; the 2 Hz pressure samples determine the bearings'
    # flow and the exhaust velocity (a different hardware flight: both off nominal).
    truth = set_many(TRUTH, {"bearing_flow": 1.1 * float(BASE.air.bearing_flow_kg_s), "exhaust_velocity": 0.95 * float(BASE.air.exhaust_velocity_m_s)})
    log = synthetic.synthesize(truth, COMMANDS, seed=1)
    result = fit(log, truth.replace(air=BASE.air), ("bearing_flow", "exhaust_velocity"))
    for n in result.names:
        rel = result.estimate[n] / float(get(truth, n)) - 1
        assert abs(float(rel)) < CLEAN_REL_TOL, (n, rel)


def test_scale_degeneracy_is_refused(clean_log):
    # Mass, inertia and every thrust scale enter the kinematics as ratios only.
    with pytest.raises(ValueError, match="cannot determine .*mass"):
        fit(clean_log, BASE, NAMES)


def test_cli_fits_and_writes_a_runnable_scenario(tmp_path, noisy_log, capsys):
    log_path = write_log(noisy_log, tmp_path / "flight.parquet")
    out = tmp_path / "fitted.toml"
    figure = tmp_path / "residuals.png"
    prior = f"mass={float(TRUTH.platform.mass_kg)}:{WEIGHED_MASS_STD_KG}"
    assert main(["fit", str(log_path), "--prior", prior, "--out", str(out), "--figure", str(figure)]) == 0
    assert figure.stat().st_size > 0
    scenario = load(out)
    agent = scenario.agents[0]
    assert abs(agent.inertia_kg_m2.value / float(TRUTH.platform.inertia_kg_m2) - 1) < NOISY_REL_TOL
    np.testing.assert_allclose([d.value for d in agent.thrust_scale], np.asarray(TRUTH.thrusters.thrust_scale), rtol=NOISY_REL_TOL)
    assert "inertia" in capsys.readouterr().out


def test_read_back_is_exact(tmp_path, noisy_log):
    for suffix in (".csv", ".parquet"):
        back = read_log(write_log(noisy_log, tmp_path / f"log{suffix}"))
        np.testing.assert_array_equal(back.position_m, noisy_log.position_m)
        np.testing.assert_array_equal(back.valves, noisy_log.valves)
        # The 2 Hz pressure samples, empty between them.
        np.testing.assert_array_equal(back.pressure_bar, noisy_log.pressure_bar)
        # Written wrapped to (-pi, pi] as motion capture exports it, unwrapped on reading.
        np.testing.assert_allclose(back.yaw_rad, noisy_log.yaw_rad, atol=1e-12)


def test_com_offset_is_recovered_and_reaches_the_scenario(tmp_path):
    from formation.fit import report
    from formation.scenario import sample

    truth = set_many(TRUTH, {"com_offset": np.array([0.012, -0.008])})
    log = synthetic.synthesize(truth, COMMANDS, seed=1)  # the fixtures' flight length: the same compiled flight
    result = fit(log, truth.replace(thrusters=TRUTH.thrusters), ("com_offset",))
    np.testing.assert_allclose(result.estimate["com_offset"], [0.012, -0.008], atol=COM_TOL_M)
    path, left_out = report.write_scenario(result, "goto_v1", tmp_path / "com.toml")
    assert left_out == []
    wp, _, _ = sample(load(path), jax.random.PRNGKey(0), dtype=jnp.float64)
    np.testing.assert_allclose(np.asarray(wp.slider.thrusters.com_offset_m[0]), result.estimate["com_offset"], atol=1e-12)
