"""A latched dock flies on as one body through the whole pipeline (slow: one
rollout compile): docking_v1 with ``latch = true``, then 15 s of flight with
the target holding station and the chaser silent."""

from pathlib import Path

import numpy as np
import pytest

from formation import rollout
from formation.scenario import loads
from formation.tasks import SUCCEEDED

#: The welded pair's centre distance after the dock, float32 re-derivation
#: of the offsets every substep, m.
RIGID_ATOL_M = 2e-5
RUNS = 4

LATER = '''
[[phases]]
name = "fly_on"
task = "fly"
duration_s = 15.0
controllers = { chaser = "idle", target = { policy = "pose_pd", gains = { omega_rad_s = 0.3, heading_omega_rad_s = 0.6 } } }
'''


def _scenario():
    raw = (Path(__file__).resolve().parents[2] / "scenarios" / "docking_v1.toml").read_text()
    raw = raw.replace("cone_half_angle_deg = 20.0", "cone_half_angle_deg = 20.0\nlatch = true")
    return loads(raw.replace("duration_s = 90.0", "duration_s = 120.0", 1) + LATER)


@pytest.mark.slow
def test_latched_pair_flies_on_as_one():
    sc = _scenario()
    out = rollout.run_batch(sc, rollout.run_keys(3, 0, RUNS), record=True)
    docked = out["phase_status"][:, 0] == SUCCEEDED
    assert docked.sum() >= RUNS - 1  # docking_v1 docks in >= 99 % of runs
    for r in np.flatnonzero(docked):
        k = int(round(out["phase_end_s"][r, 0] / sc.control_dt_s))  # first step flown latched: k
        s = out["traj/state"][r]
        d = np.linalg.norm(s[:, 0, :2] - s[:, 1, :2], axis=-1)
        np.testing.assert_allclose(d[k:], d[k], atol=RIGID_ATOL_M)
        np.testing.assert_array_equal(out["traj/latch_root"][r, k:], np.broadcast_to([1, -1], (len(d) - k, 2)))
        assert out["phase_status"][r, 1] == SUCCEEDED
        assert out["contact_event_count"][r].tolist() == [0, 0]  # the capture is no contact event
        assert not out["traj/collided_with"][r, k:].any()  # the weld exchanges no impulses (the capture may have)
