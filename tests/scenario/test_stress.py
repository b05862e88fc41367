"""The stress suite (``scenarios/stress/``, issue 13) loads and flies: a few
dispersed runs of each, one compile each, with the bundled controllers.

The success rates over 200 runs (``formation sweep <file> --runs 200``) are in
``docs/scenarios.md``; here a scenario that reaches 95 % there must succeed in
most of its few runs, and every failed run must fail for the reason the docs
give (no new failure mode).
"""

import jax

jax.config.update("jax_enable_x64", True)

from pathlib import Path

import numpy as np
import pytest

from formation.rollout import run_batch, run_keys
from formation.scenario import load
from formation.tasks import Failure

STRESS = Path(__file__).resolve().parents[2] / "scenarios" / "stress"
RUNS = 8
SEED = 13
#: Of RUNS runs, the least that must succeed where the 200-run rate is >= 95 %.
MIN_OF_FEW = 6

#: name -> (reaches 95 % over 200 runs, the failures docs/scenarios.md explains).
EXPECT = {
    "docking_spin_v1": (True, {Failure.TIMEOUT, Failure.HARD_DOCK}),
    "docking_noise_v1": (False, {Failure.TIMEOUT, Failure.HARD_DOCK}),
    "docking_stuck_closed_v1": (True, {Failure.TIMEOUT, Failure.HARD_DOCK}),
    "docking_stuck_open_v1": (True, {Failure.TIMEOUT, Failure.HARD_DOCK, Failure.GROUNDED}),
    "formation_tilt_v1": (True, {Failure.TIMEOUT}),
    "formation_dropout_v1": (True, {Failure.TIMEOUT}),
    "formation_tilt_dropout_v1": (True, {Failure.TIMEOUT}),
    "rendezvous_eight_v1": (True, {Failure.TIMEOUT}),
}
#: Of RUNS runs of the eight-slider rendezvous (CBF filter on), the most that
#: may have a slider-slider contact (the 200-run count is in docs/scenarios.md;
#: without the filter every run has several).
MAX_RUNS_WITH_CONTACT = 1


def test_every_stress_file_is_listed():
    assert {p.stem for p in STRESS.glob("*.toml")} == set(EXPECT)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECT))
def test_stress_scenario_flies(name):
    scenario = load(STRESS / f"{name}.toml")
    out = run_batch(scenario, run_keys(SEED, 0, RUNS))
    ok = out["success"]
    reaches, reasons = EXPECT[name]
    if reaches:
        assert ok.sum() >= MIN_OF_FEW, f"{name}: {ok.sum()} of {RUNS}"
    codes = {Failure(int(c)) for c in np.unique(out["phase_failure"][~ok]) if c}
    assert codes <= reasons, f"{name}: failures {codes - reasons} not explained in docs/scenarios.md"
    if name == "rendezvous_eight_v1":
        touched = out["pair_contact_events"].sum(axis=(1, 2)) > 0
        assert touched.sum() <= MAX_RUNS_WITH_CONTACT, f"{name}: contact in {touched.sum()} of {RUNS} runs"
