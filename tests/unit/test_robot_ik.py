"""Damped-least-squares IK (services/robot/ik.py) on the real Pinocchio Panda."""

import numpy as np
import pinocchio as pin
import pytest

from common import panda
from schemas.messages import RobotStatus
from services.robot.ik import DlsIk
from services.robot.params import CONTROL_PERIOD_S, RobotParams


@pytest.fixture(scope="module")
def arm():
    return panda.load_pinocchio_arm()


class IkRun:
    """Iterates the IK from a start configuration and checks every command against the limits."""

    def __init__(self, arm, params=None, q=None):
        self.params = params or RobotParams()
        self.ik = DlsIk(arm, self.params)
        self.q = np.array(panda.HOME_Q if q is None else q, dtype=float)
        self.lower, self.upper = arm.lowerPositionLimit, arm.upperPositionLimit
        self.margin = self.params.joint_limit_margin_rad
        self.statuses = set()
        self.max_cond = 0.0
        self.last = None

    def run(self, position, rotation, ticks):
        caps = self.params.joint_step_caps_rad
        for _ in range(ticks):
            before = self.ik.tcp_pose(self.q)
            step = self.ik.step(self.q, position, rotation)
            dq = step.q - self.q
            assert np.all(np.abs(dq) <= caps + 1e-12), "joint step cap exceeded"
            lo, hi = self.lower + self.margin, self.upper - self.margin
            inside = (self.q >= lo) & (self.q <= hi)
            assert np.all(~inside | ((step.q >= lo - 1e-12) & (step.q <= hi + 1e-12))), (
                "entered the margin"
            )
            assert np.all((step.q >= self.lower) & (step.q <= self.upper)), "joint limit exceeded"
            after = self.ik.tcp_pose(step.q)
            # first-order TCP step cap; the chord of a 1 mm arc differs by far less than 5 %
            tcp_step = np.linalg.norm(after.translation - before.translation)
            assert tcp_step <= 1.05 * self.params.ee_speed_limit_m_s * CONTROL_PERIOD_S
            self.q = step.q
            self.statuses.add(step.status)
            self.max_cond = max(self.max_cond, step.condition)
            self.last = step
        return self.ik.tcp_pose(self.q)


def pose_at(arm, q):
    data = arm.createData()
    pin.framesForwardKinematics(arm, data, q)
    return pin.SE3(data.oMf[arm.getFrameId(panda.TCP_FRAME)])


def test_ik_converges_to_reachable_targets(arm):
    rng = np.random.default_rng(7)
    for _ in range(8):
        q_goal = panda.HOME_Q + rng.uniform(-0.4, 0.4, 7)
        goal = pose_at(arm, q_goal)
        run = IkRun(arm)
        reached = run.run(goal.translation, goal.rotation, 1000)
        assert np.linalg.norm(reached.translation - goal.translation) < 1e-5
        assert np.linalg.norm(pin.log3(goal.rotation @ reached.rotation.T)) < 1e-4
        assert run.last.position_error_m < 1e-5 and run.last.status is RobotStatus.OK


def test_joint_limit_stops_a_joint_at_its_margin_and_the_others_keep_going(arm):
    home = pose_at(arm, panda.HOME_Q)
    # a 3 rad turn about the tool axis needs joint 7 beyond its limit (home 0.785, limit 2.897)
    turned = home.rotation @ pin.exp3(np.array([0.0, 0.0, 3.0]))
    run = IkRun(arm)
    run.run(home.translation, turned, 3000)
    assert RobotStatus.JOINT_LIMIT in run.statuses
    assert run.q[6] == pytest.approx(arm.upperPositionLimit[6] - run.margin, abs=1e-9)
    reached = run.ik.tcp_pose(run.q)
    assert (
        np.linalg.norm(reached.translation - home.translation) < 0.01
    )  # position kept while turning


def test_singular_stretched_pose_slows_then_halts_and_backing_out_is_allowed(arm):
    p = RobotParams()
    home = pose_at(arm, panda.HOME_Q)
    run = IkRun(arm, p)
    run.run(np.array([0.8, 0.0, 0.3]), home.rotation, 3000)  # out of reach: the arm stretches
    assert (
        RobotStatus.SINGULARITY_SLOWDOWN in run.statuses
        and RobotStatus.SINGULARITY_HALT in run.statuses
    )
    assert run.max_cond <= p.singularity_halt_cond
    assert run.last.condition > p.singularity_slowdown_cond
    stretched = run.q.copy()
    run.run(home.translation, home.rotation, 3000)  # back to home: κ decreases, never blocked
    assert run.last.condition < p.singularity_slowdown_cond
    assert np.linalg.norm(run.ik.tcp_pose(run.q).translation - home.translation) < 1e-4
    assert np.abs(run.q - stretched).max() > 0.5


def test_ik_starting_at_a_singularity_can_leave_it(arm):
    q = panda.HOME_Q.copy()
    q[1], q[3] = 0.3, -0.5  # κ ≈ 400
    run = IkRun(arm, q=q)
    assert np.linalg.cond(run.ik.jacobian(q)) > 100
    home = pose_at(arm, panda.HOME_Q)
    reached = run.run(home.translation, home.rotation, 3000)
    assert np.linalg.norm(reached.translation - home.translation) < 1e-4
    assert run.last.condition < 17


def test_step_caps_bound_joint_and_tcp_motion_towards_a_far_target(arm):
    home = pose_at(arm, panda.HOME_Q)
    run = IkRun(arm)
    run.run(
        home.translation + np.array([0.0, 0.35, -0.2]), home.rotation, 200
    )  # caps checked per tick
    moved = run.ik.tcp_pose(run.q).translation - home.translation
    assert np.linalg.norm(moved) <= 200 * 1e-3 + 1e-9
    assert np.linalg.norm(moved) > 0.05, "the target is reachable: the arm must move"
