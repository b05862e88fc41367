"""The rollout and the functional env fly the same control step
(:mod:`formation.pipeline`): for the same scenario, seed and controller they
give the same trajectory (``tests/flights.py``: noise-free ``goto_v1`` under
``pose_pd``, float64, so the only difference left is rounding). What is
compared is the action path, the world, the phase machine and the
terminations.
"""

import numpy as np

from formation.tasks import SUCCEEDED

#: Position agreement between the rollout and the env, m (float64 rounding
#: through the normalized wrench action and the allocator over 60 steps).
POSITION_TOL_M = 1e-9
#: Heading and velocity agreement (rad, m/s, rad/s).
STATE_TOL = 1e-9


def test_rollout_and_env_fly_the_same_trajectory(goto_pd_flight):
    f = goto_pd_flight
    states = np.asarray(f.after.world.sliders.state)
    assert states.shape == f.rollout["traj/state"].shape == (f.scenario.n_steps, 1, 6)
    np.testing.assert_allclose(states[..., :2], f.rollout["traj/state"][..., :2], rtol=0, atol=POSITION_TOL_M)
    np.testing.assert_allclose(states[..., 2:], f.rollout["traj/state"][..., 2:], rtol=0, atol=STATE_TOL)
    np.testing.assert_array_equal(np.asarray(f.before.timeline.phase), f.rollout["traj/phase"])


def test_rollout_and_env_agree_on_the_outcome(goto_pd_flight):
    f = goto_pd_flight
    out = f.rollout
    assert out["success"]  # pose_pd reaches the centre: the comparison covers a phase ending
    status = np.asarray(f.final.timeline.status)
    np.testing.assert_array_equal(status, out["phase_status"])
    assert np.all(status == SUCCEEDED)
    # The env terminates the agent at the step the rollout's timeline finishes.
    finished_at = int(np.argmax(out["traj/done"]))
    terminated = np.asarray(f.after.terminated)
    assert not terminated[:finished_at].any() and terminated[finished_at:].all()
