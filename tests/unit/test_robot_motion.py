"""The compiled pose limiter's pieces (services/robot/motion.py) against Pinocchio."""

import numpy as np
import pinocchio as pin
import pytest

from services.robot.motion import LimitedPose, rotation_exp


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-7, 1e-3, 1.0, 3.1])
def test_the_rotation_exp_is_pinocchios(angle):
    rng = np.random.default_rng(int(angle * 1e3))
    for _ in range(20):
        axis = rng.normal(size=3)
        w = angle * axis / np.linalg.norm(axis)
        np.testing.assert_allclose(rotation_exp(w), pin.exp3(w), atol=1e-15)


def test_a_step_reports_how_far_the_new_pose_is_from_the_goal():
    start = pin.exp3(np.array([0.1, -0.2, 0.3]))
    pose = LimitedPose(np.zeros(3), np.asfortranarray(start), 1.0, 10.0, 2.0, 20.0, 0.001)
    goal_position, goal_rotation = np.array([0.1, 0.0, 0.0]), np.eye(3)
    for _ in range(5):
        lag_m, lag_rad = pose.approach(goal_position, goal_rotation)
    assert lag_m == pytest.approx(np.linalg.norm(goal_position - pose.position), abs=1e-15)
    assert lag_rad == pytest.approx(
        np.linalg.norm(pin.log3(goal_rotation @ pose.rotation.T)), abs=1e-9
    )
    np.testing.assert_allclose(pose.rotation @ pose.rotation.T, np.eye(3), atol=1e-14)
    assert pose.velocity[0] == pytest.approx(5 * 10.0 * 0.001)  # accelerating at a_max from rest
