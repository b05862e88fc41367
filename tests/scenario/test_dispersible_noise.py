"""``choice([...])`` and the dispersible sensing-noise, dropout and thrust-noise
fields (issue 13): they load, range-check every value, and reach the world."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from formation.errors import ScenarioError
from formation.scenario import dispersion_names, loads, sample
from formation.scenario.dist import Choice, draw

#: Of DRAWS equally likely draws of 3 values, each value's share may be off by this.
SHARE_TOL = 0.05
DRAWS = 3000

BASE = """
format = 1
name = "noise_v1"
duration_s = 10.0
[sensing]
{sensing}
[disturbance]
{disturbance}
[[agents]]
name = "a"
position_m = [1.0, 1.0]
[[agents]]
name = "b"
position_m = [2.0, 1.0]
[[phases]]
name = "p"
task = "fly"
timeout_s = 10.0
duration_s = 10.0
"""


def _load(sensing="", disturbance=""):
    return loads(BASE.format(sensing=sensing, disturbance=disturbance))


def test_choice_draws_each_value_equally():
    d = Choice((0.4, 0.5, 0.6))
    v = np.asarray(jax.vmap(lambda k: draw(d, k, jnp.float32))(jax.random.split(jax.random.PRNGKey(0), DRAWS)))
    vals, counts = np.unique(v, return_counts=True)
    np.testing.assert_allclose(vals, [0.4, 0.5, 0.6], rtol=1e-6)
    np.testing.assert_allclose(counts / DRAWS, 1 / 3, atol=SHARE_TOL)


def test_noise_fields_disperse_into_the_world():
    s = _load(
        'dropout = "choice([0.4, 0.6])"\nneighbour_position_std_m = "uniform(0.03, 0.05)"',
        "thrust_noise_std = { choice = [0.05, 0.15] }",
    )
    names = dispersion_names(s)
    assert {"sensing.dropout", "sensing.neighbour_position_std_m", "disturbance.thrust_noise_std"} <= set(names)
    seen = set()
    for k in range(16):
        wp, _, run = sample(s, jax.random.PRNGKey(k), dtype=jnp.float32)
        assert float(wp.sensing.dropout_prob) == pytest.approx(float(run.dispersion["sensing.dropout"]))
        assert 0.03 <= float(wp.sensing.neighbour_position_std_m) <= 0.05
        assert float(wp.disturbance.thrust_noise_std) == pytest.approx(float(run.dispersion["disturbance.thrust_noise_std"]))
        seen.add(round(float(run.dispersion["sensing.dropout"]), 3))
    assert seen == {0.4, 0.6}


def test_fixed_noise_keeps_its_meaning():
    """A number still means that number, and is not a dispersion output."""
    s = _load("dropout = 0.3\nheading_std_deg = 2.0", "thrust_noise_std = 0.1")
    wp, _, _ = sample(s, jax.random.PRNGKey(0), dtype=jnp.float32)
    assert float(wp.sensing.dropout_prob) == pytest.approx(0.3)
    assert float(wp.sensing.heading_std_rad) == pytest.approx(np.deg2rad(2.0))
    assert float(wp.disturbance.thrust_noise_std) == pytest.approx(0.1)
    assert not any(n.startswith(("sensing.", "disturbance.")) for n in dispersion_names(s))


@pytest.mark.parametrize(
    "sensing, message",
    [
        ('dropout = "choice([0.4, 1.5])"', "choice value 1.5 must be <= 1"),
        ('dropout = "choice([])"', "needs at least one value"),
        ('position_std_m = "uniform(-0.1, 0.1)"', "must be >= 0"),
        ('dropout = { choice = 0.4 }', "must be an array of numbers"),
    ],
)
def test_bad_noise_values_name_the_field(sensing, message):
    with pytest.raises(ScenarioError, match=message) as e:
        _load(sensing)
    assert "sensing." in str(e.value)
