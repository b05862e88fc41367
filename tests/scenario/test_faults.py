"""Bernoulli faults (``[[agents.faults]]``): a fault acts from its onset and
not before (in the valves and in the allocator), the probability's edge cases
are exact, the draws are seeded and recorded by field path, and a bad field
names the file, the field and the value."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import pytest

from formation import world
from formation.scenario import ScenarioError, dispersion_names, loads, sample

#: Control steps flown by the onset tests (10 s: the onset at 5 s is step 10).
STEPS = 20
ONSET_STEP = 10
#: Runs drawn by the sampling tests.
KEYS = 256
#: Binomial tolerance on a drawn fraction: 4 standard deviations of KEYS draws at p = 0.5.
FRACTION_TOL = 4 * 0.5 / np.sqrt(KEYS)


def _text(fault: str, extra: str = "") -> str:
    return f"""
name = "fault_v1"
duration_s = 10.0
[disturbance]
thrust_noise_std = 0.0
[[agents]]
name = "a"
position_m = ["uniform(1.9, 2.1)", 2.0]
{extra}
[[agents.faults]]
{fault}
[[phases]]
task = "fly"
duration_s = 10.0
"""


@jax.jit
def _fly(wp, ws, key):
    """STEPS control steps commanding no wrench: states, valve open fractions, air used."""

    def body(ws, k):
        ws, ev = world.step_wrench(wp, ws, jnp.zeros((wp.n_agents, 3), wp.dtype), key=k)
        return ws, (ws.sliders.state, ev.valve_open_fraction, ev.air_used_kg)

    return jax.lax.scan(body, ws, jax.random.split(key, STEPS))[1]


def _flight(fault: str):
    sc = loads(_text(fault), source="fault.toml")
    wp, ws, _ = sample(sc, jax.random.PRNGKey(1), dtype=jnp.float64)
    return _fly(wp, ws, jax.random.PRNGKey(2))


@pytest.fixture(scope="module")
def healthy():
    # probability 0: the same pytree (one compile for every flight here), no fault.
    return _flight('probability = 0.0\nthruster = 1\nstuck = "open"\nstart_s = 5.0')


def test_fault_changes_nothing_before_its_onset_and_acts_after(healthy):
    faulty = _flight('thruster = 1\nstuck = "open"\nstart_s = 5.0')
    (s0, open0, air0), (s1, open1, air1) = healthy, faulty
    np.testing.assert_array_equal(s1[:ONSET_STEP], s0[:ONSET_STEP])
    np.testing.assert_array_equal(open1[:ONSET_STEP], open0[:ONSET_STEP])
    assert np.all(open0 == 0)  # no command, no fault: every valve shut
    # From the onset on: thruster 1 is open all the time, the allocator
    # fires others against it, and more air is used.
    assert np.all(open1[ONSET_STEP:, 0, 0] == 1.0)
    assert np.all(np.sum(open1[ONSET_STEP:, 0, 1:], axis=-1) > 0)
    assert np.all(air1[ONSET_STEP:] > air0[ONSET_STEP:])


def test_onset_inside_a_control_step_acts_from_its_substep(healthy):
    _, opened, _ = _flight('thruster = 1\nstuck = "open"\nstart_s = 5.25')
    assert np.all(opened[:ONSET_STEP, 0, 0] == 0.0)
    assert opened[ONSET_STEP, 0, 0] == pytest.approx(0.5)  # substeps 25..49 of 50
    assert np.all(opened[ONSET_STEP + 1 :, 0, 0] == 1.0)


def test_fault_from_zero_is_a_static_stuck_list():
    """The default onset (0) keeps the meaning of ``stuck_open``/``stuck_closed``."""
    a = loads(_text('thruster = 4\nstuck = "closed"'), source="a.toml")
    b = loads(_text('probability = 0.0\nstuck = "closed"', extra="stuck_closed = [4]"), source="b.toml")
    ta = sample(a, jax.random.PRNGKey(0))[0].slider.thrusters
    tb = sample(b, jax.random.PRNGKey(0))[0].slider.thrusters
    for f in ("stuck_closed", "stuck_open", "fault_start_s"):
        np.testing.assert_array_equal(getattr(ta, f), getattr(tb, f), err_msg=f)


def _draws(text: str):
    sc = loads(text, source="fault.toml")
    keys = jax.random.split(jax.random.PRNGKey(3), KEYS)
    wp, _, run = jax.vmap(lambda k: sample(sc, k))(keys)
    return sc, wp.slider.thrusters, run.dispersion


@pytest.mark.parametrize("p", [0.0, 1.0])
def test_probability_zero_and_one_are_exact(p):
    sc, th, _ = _draws(_text(f'probability = {p}\nstuck = "random"'))
    faulty = np.any(np.asarray(th.stuck_closed | th.stuck_open), axis=(-1, -2))
    assert np.all(faulty == bool(p))
    assert "agents[0].faults[0].happens" not in dispersion_names(sc)  # not random


def test_random_fault_draws_are_seeded_and_recorded():
    text = _text('probability = 0.5\nthruster = "choice([2, 6])"\nstuck = "random"\nstart_s = "uniform(1, 9)"')
    sc, th, disp = _draws(text)
    _, th2, disp2 = _draws(text)
    for k in disp:
        np.testing.assert_array_equal(disp[k], disp2[k], err_msg=k)
    happens = np.asarray(disp["agents[0].faults[0].happens"]) > 0.5
    assert abs(happens.mean() - 0.5) < FRACTION_TOL
    thr = np.asarray(disp["agents[0].faults[0].thruster"])
    assert set(np.unique(thr).tolist()) == {2.0, 6.0}
    stuck_open = np.asarray(disp["agents[0].faults[0].stuck_open"]) > 0.5
    assert abs(stuck_open.mean() - 0.5) < FRACTION_TOL
    # The masks are what was drawn: the chosen thruster, the chosen mode, the onset.
    closed, opened, start = (np.asarray(getattr(th, f))[:, 0] for f in ("stuck_closed", "stuck_open", "fault_start_s"))
    rows = np.arange(KEYS)
    col = thr.astype(int) - 1
    np.testing.assert_array_equal(opened[rows, col], happens & stuck_open)
    np.testing.assert_array_equal(closed[rows, col], happens & ~stuck_open)
    assert np.sum(closed | opened) == np.sum(happens)  # one thruster at most
    np.testing.assert_array_equal(start[rows, col][happens], np.asarray(disp["agents[0].faults[0].start_s"])[happens])
    # Editing another field leaves the fault draws alone (keys from field paths).
    _, _, disp3 = _draws(text.replace("[1.9, 2.1]", "[1.5, 2.5]"))
    for k in disp:
        if "faults" in k:
            np.testing.assert_array_equal(disp[k], disp3[k], err_msg=k)


def test_default_thruster_is_any_of_the_eight():
    _, _, disp = _draws(_text('stuck = "open"'))
    assert set(np.unique(np.asarray(disp["agents[0].faults[0].thruster"])).tolist()) == {float(k) for k in range(1, 9)}


@pytest.mark.parametrize(
    "fault, field, message",
    [
        ('thruster = 9\nstuck = "open"', "agents[0].faults[0].thruster = 9", "must be <= 8"),
        ('thruster = 2.5\nstuck = "open"', "agents[0].faults[0].thruster = 2.5", "thruster number"),
        ('thruster = "uniform(1, 8)"\nstuck = "open"', 'agents[0].faults[0].thruster = "uniform(1, 8)"', "thruster number"),
        ('thruster = "choice([1, 1])"\nstuck = "open"', "agents[0].faults[0].thruster", "twice"),
        ('stuck = "sideways"', 'agents[0].faults[0].stuck = "sideways"', "open, closed, random"),
        ('probability = 1.5\nstuck = "open"', "agents[0].faults[0].probability = 1.5", "must be <= 1"),
        ('stuck = "open"\nstart_s = -1.0', "agents[0].faults[0].start_s = -1.0", "must be >= 0"),
        ('stuck = "open"\nonset_s = 2.0', "agents[0].faults[0].onset_s = 2.0", "unknown field"),
        ("thruster = 1", "agents[0].faults[0].stuck", "required"),
    ],
)
def test_bad_fault_fields_name_file_field_and_value(fault, field, message):
    with pytest.raises(ScenarioError) as exc:
        loads(_text(fault), source="bad.toml")
    text = str(exc.value)
    assert text.startswith(f"bad.toml: {field}") and message in text, text
