"""Every bundled scenario (``bundled_names()``) flies under jit and vmap: 200
dispersed runs in one compiled call each, and its bundled controllers succeed
in >= 95 % of them (seeded); the budget-too-small scenario fails by grounding,
never otherwise.

This is the expensive module (one XLA compile per scenario); the runs are
float32, as the sweep flies them.
"""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest

from formation.rollout import run_batch, run_keys
from formation.scenario import bundled_names, dispersion_names, load
from formation.tasks import FAILED, SUCCEEDED, Failure

RUNS = 200
SEED = 2024
MIN_SUCCESS = 0.95
#: What each bundled scenario's own controllers do; every bundled name is listed
#: (checked below), and every one is flown by a test of this module.
EXPECTED = {
    "initial_trial_v1": "succeed",
    "open_loop_ramp_v1": "succeed",
    "rendezvous_v1": "succeed",
    "rendezvous_attrition_v1": "succeed",  # s4 grounds and leaves (agent_failure = "leave"); the others gather
    "docking_v1": "succeed",
    "formation_v1": "succeed",
    "chained_v1": "succeed",
    "leader_path_v1": "succeed",
    "fault_hold_dock_v1": "succeed",
    "docking_low_air_v1": "ground",  # the budget too small, by design
    "goto_v1": "succeed",  # the env's training scenario, flown by its own pose_pd here
    "pursuit_v1": "succeed",  # the classical pursuer captures the evader (the task's success)
    "grid16_v1": "succeed",  # sixteen sliders close into a 4 x 4 grid
}
SCENARIOS = tuple(n for n in bundled_names() if EXPECTED.get(n) == "succeed")

#: Success rates measured by this module, for the summary line.
MEASURED: dict[str, float] = {}


def _fly(name):
    scenario = load(name)
    out = run_batch(scenario, run_keys(SEED, 0, RUNS))
    return scenario, out


def _check_outputs(scenario, out):
    a, p = scenario.n_agents, len(scenario.phases)
    assert out["success"].shape == (RUNS,)
    assert out["phase_status"].shape == (RUNS, p) and out["phase_failure"].shape == (RUNS, p)
    for k in ("air_used_kg", "final_pressure_bar", "initial_pressure_bar", "collision_count", "edge_hit_count", "grounded", "lost"):
        assert out[k].shape == (RUNS, a), k
    assert np.all(out["air_used_kg"] > 0)
    assert np.all(out["final_pressure_bar"] < out["initial_pressure_bar"])
    assert np.all(np.isfinite(out["end_time_s"])) and np.all(out["end_time_s"] <= scenario.duration_s + 1e-3)
    # Successful runs: every phase succeeded, with a time to success.
    ok = out["success"]
    assert np.all(out["phase_status"][ok] == SUCCEEDED)
    assert np.all(np.isfinite(out["phase_time_s"][ok]))
    # Failed runs: exactly one failed phase, nothing after it reached.
    for r in np.where(~ok)[0]:
        st = out["phase_status"][r]
        first = int(np.argmax(st == FAILED))
        assert np.sum(st == FAILED) == 1 and out["phase_failure"][r, first] != 0
        assert np.all(st[first + 1 :] == 0)
    names = {k[len("dispersion/") :] for k in out if k.startswith("dispersion/")}
    assert names == set(dispersion_names(scenario))
    for k in names:
        assert out[f"dispersion/{k}"].shape == (RUNS,)


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_bundled_controllers_succeed(name):
    scenario, out = _fly(name)
    _check_outputs(scenario, out)
    rate = float(out["success"].mean())
    MEASURED[name] = rate
    fails = {Failure(int(c)).name: int(n) for c, n in zip(*np.unique(out["phase_failure"], return_counts=True)) if c}
    assert rate >= MIN_SUCCESS, f"{name}: success {rate:.3f} < {MIN_SUCCESS}; failures {fails}"


@pytest.mark.slow
def test_initial_trial_flies_about_seven_minutes():
    scenario, out = _fly("initial_trial_v1")  # cached compile: same keys, same results
    flight = out["phase_time_s"][:, 0]
    assert np.nanmean(flight) == pytest.approx(420.0, abs=30.0)
    assert np.all(out["grounded"][out["success"]])
    out2 = run_batch(scenario, run_keys(SEED, 0, RUNS))
    for k in out:
        np.testing.assert_array_equal(out[k], out2[k], err_msg=k)  # deterministic per key


@pytest.mark.slow
def test_budget_too_small_fails_by_grounding():
    scenario, out = _fly("docking_low_air_v1")
    _check_outputs(scenario, out)
    assert not out["success"].any()
    assert np.all(out["phase_status"][:, 0] == FAILED)
    assert np.all(out["phase_failure"][:, 0] == Failure.GROUNDED)
    assert np.all(out["grounded"][:, 0]) and not out["grounded"][:, 1].any()
    assert np.all(out["end_time_s"] < 30.0)


def test_every_bundled_scenario_has_an_expectation():
    assert set(bundled_names()) == set(EXPECTED)
