"""RobotParams.start_tcp_position_m: the arm starts with its TCP there, pointing down as at the
ready pose, and keeps that posture; a start out of reach is a clear error. Shapes are placed so
that their whole box lies in the arm's dexterous region."""

import numpy as np
import pytest

from common import panda
from services.robot.core import RobotCore
from services.robot.ik import UnreachablePose
from services.robot.params import RobotParams
from sim.paths import SHAPE_SIZE_M
from teleop.up import SHAPE_BOX_BOTTOM_CENTRE_M, StackOptions, shape_start_tcp


def test_the_robot_starts_with_its_tcp_where_asked_pointing_down_as_at_the_ready_pose():
    ready = RobotCore()
    core = RobotCore(RobotParams(start_tcp_position_m=(0.35, 0.1, 0.3)))
    np.testing.assert_allclose(core.sim.tcp_position, (0.35, 0.1, 0.3), atol=1e-4)
    angle = np.degrees(
        np.arccos(np.clip(abs(np.dot(core.sim.tcp_quaternion, ready.sim.tcp_quaternion)), -1, 1))
        * 2
    )
    assert angle < 0.05
    np.testing.assert_allclose(core.ik.q_home, core.q_cmd)  # the posture task keeps this elbow
    assert not np.allclose(core.q_cmd, panda.HOME_Q, atol=0.05)


def test_a_start_out_of_reach_is_a_clear_error():
    with pytest.raises(UnreachablePose, match="not reached"):
        RobotCore(RobotParams(start_tcp_position_m=(1.5, 0.0, 0.5)))


def test_a_shape_box_lies_where_the_arm_is_far_from_singular():
    # the box's corners in the base frame, from each shape's start point
    for shape in ("square", "triangle", "circle", "pentagram"):
        start = np.array(shape_start_tcp(shape))
        assert (
            abs(start[2] - SHAPE_BOX_BOTTOM_CENTRE_M[2]) < 1e-12
        )  # every shape starts at the box's bottom
        assert abs(start[1] - SHAPE_BOX_BOTTOM_CENTRE_M[1]) <= SHAPE_SIZE_M / 2 + 1e-12
    core = RobotCore()
    bottom = np.array(SHAPE_BOX_BOTTOM_CENTRE_M)
    rotation = core.ik.tcp_pose(panda.HOME_Q).rotation
    for dy, dz in ((-0.15, 0.0), (0.15, 0.0), (-0.15, 0.3), (0.15, 0.3), (0.0, 0.3)):
        q = core.ik.solve(
            panda.HOME_Q, bottom + (0.0, dy * SHAPE_SIZE_M / 0.3, dz * SHAPE_SIZE_M / 0.3), rotation
        )
        s = np.linalg.svd(core.ik.jacobian(q), compute_uv=False)
        assert s[0] / s[-1] < core.params.singularity_slowdown_cond


def test_the_stack_starts_the_robot_at_the_shape_start_but_not_for_paths():
    robot = StackOptions(shape="circle").specs_by_name()["robot"]
    assert robot.args[robot.args.index("--start-tcp") + 1] == "0.3070,0.0000,0.3000"
    assert "--start-tcp" not in StackOptions(path="some.csv").specs_by_name()["robot"].args
