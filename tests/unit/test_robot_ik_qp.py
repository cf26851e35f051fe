"""The QP IK (services/robot/ik/qp.py), the orientation mapping, the limit profiles and the human
motions' generator, on the real Pinocchio Panda."""

import numpy as np
import pinocchio as pin
import pytest

from common import panda
from schemas.messages import RobotStatus
from services.robot.ik import QpIk, make_ik
from services.robot.orientation_mapping import OrientationMapping, yaw_of
from services.robot.params import CONTROL_PERIOD_S, RobotParams
from sim.human_motions import MOTIONS, displacement
from teleop.tracking import motion_delay_s


@pytest.fixture(scope="module")
def arm():
    return panda.load_pinocchio_arm()


def test_qp_tracks_a_moving_target_within_every_joint_limit(arm):
    p = RobotParams(ik_solver="qp")
    ik = make_ik(arm, p)
    assert isinstance(ik, QpIk)
    q = panda.HOME_Q.copy()
    ik.update_kinematics(q)
    p0, R0 = ik.tcp_position.copy(), ik.tcp_rotation.copy()
    caps, accel = p.joint_step_caps_rad, np.array(p.joint_accel_limits_rad_s2) * CONTROL_PERIOD_S**2
    dq_prev, errors = np.zeros(7), []
    for k in range(3000):
        t = k * CONTROL_PERIOD_S
        target = p0 + np.array(
            [0.0, 0.08 * np.sin(2 * np.pi * t), 0.04 * (1 - np.cos(2 * np.pi * t))]
        )
        twist = np.array(
            [
                0.0,
                0.16 * np.pi * np.cos(2 * np.pi * t),
                0.08 * np.pi * np.sin(2 * np.pi * t),
                0,
                0,
                0,
            ]
        )
        step = ik.step(q, target, R0, twist, kinematics_of_q=True)
        dq = step.q - q
        assert np.all(np.abs(dq) <= caps + 1e-12)
        assert np.all(np.abs(dq - dq_prev) <= accel + 1e-12)
        q, dq_prev = step.q, dq
        errors.append(np.linalg.norm(ik.tcp_position - target))
        assert step.status is RobotStatus.OK
    assert max(errors[500:]) < 2e-3


@pytest.mark.xfail(
    strict=True,
    reason="weights, not a strict hierarchy: with qp_orientation_weight 0.1 the QP gives "
    "up 65 mm of position to a wrist at its limits (docs/ik.md, not done)",
)
def test_qp_keeps_position_where_orientation_cannot_follow(arm):
    ik = make_ik(arm, RobotParams(ik_solver="qp"))
    q = panda.HOME_Q.copy()
    home = ik.tcp_pose(q)
    goal_rotation = (
        pin.exp3(np.array([0.0, 2.5, 0.0])) @ home.rotation
    )  # a wrist flip it cannot make at once
    for _ in range(3000):
        step = ik.step(q, home.translation, goal_rotation)
        q = step.q
    assert np.linalg.norm(ik.tcp_pose(q).translation - home.translation) < 0.02
    assert step.orientation_error_rad < 2.0
    lo, hi = arm.lowerPositionLimit, arm.upperPositionLimit
    assert np.all((q >= lo) & (q <= hi))


def test_qp_stops_a_joint_before_its_limit(arm):
    p = RobotParams(ik_solver="qp")
    ik = make_ik(arm, p)
    q = panda.HOME_Q.copy()
    home = ik.tcp_pose(q)
    statuses = set()
    for _ in range(4000):  # far below the base: the arm folds until a joint meets its margin
        step = ik.step(q, home.translation + np.array([-0.4, 0.0, -0.6]), home.rotation)
        q = step.q
        statuses.add(step.status)
    margin = p.joint_limit_margin_rad
    assert np.all(q >= arm.lowerPositionLimit + margin - 1e-9) and np.all(
        q <= arm.upperPositionLimit - margin + 1e-9
    )
    assert RobotStatus.JOINT_LIMIT in statuses


def test_orientation_modes():
    reference = pin.exp3(np.array([0.3, -0.2, 0.1]))
    tilt_and_turn = pin.exp3(np.array([0.0, 0.0, 0.5])) @ pin.exp3(np.array([0.4, 0.0, 0.0]))
    target = tilt_and_turn @ reference
    full = OrientationMapping("full")
    assert full.apply(target) is target
    none = OrientationMapping("none")
    none.apply(reference)
    assert np.allclose(none.apply(target), reference)
    yaw = OrientationMapping("yaw", scale=0.5)
    yaw.apply(reference)
    mapped = yaw.apply(target) @ reference.T
    assert np.allclose(pin.log3(mapped), [0.0, 0.0, 0.25], atol=1e-9)
    half = OrientationMapping("full", scale=0.5)
    half.apply(reference)
    assert np.allclose(
        pin.log3(half.apply(target) @ reference.T), 0.5 * pin.log3(tilt_and_turn), atol=1e-9
    )
    half.release()
    assert np.allclose(half.apply(target), target)  # a new engagement maps from its own start
    assert abs(yaw_of(pin.exp3(np.array([0.0, 0.0, -1.2]))) + 1.2) < 1e-12
    with pytest.raises(ValueError):
        OrientationMapping("roll")


def test_limits_profiles_and_ceiling():
    datasheet = RobotParams.with_limits("datasheet")
    assert datasheet.ee_speed_limit_m_s == 1.7 and datasheet.ee_accel_limit_m_s2 == 13.0
    assert datasheet.above_datasheet == []
    conservative = RobotParams.with_limits("conservative")
    assert conservative.ee_speed_limit_m_s < 1.7 and conservative.above_datasheet == []
    assert RobotParams.with_limits("sim") == RobotParams()
    above = (
        RobotParams().above_datasheet
    )  # the simulation's defaults: joint accelerations 4x, 3 rad/s
    assert any("joint_accel_limits_rad_s2 joint 2" in a for a in above)
    assert any("ee_angular_speed_limit_rad_s" in a for a in above)
    assert (
        RobotParams.with_limits("datasheet", ee_speed_limit_m_s=0.5).ee_speed_limit_m_s == 0.5
    )  # fields win
    with pytest.raises(ValueError, match="unknown limits"):
        RobotParams.with_limits("fast")


def test_human_motions_are_fast_large_and_reachable():
    from sim.script import START_BOX_M

    for name in MOTIONS:
        t, d = displacement(name)
        assert (
            np.all(np.diff(t) > 0) and np.allclose(d[0], 0.0) and np.allclose(d[-1], 0.0, atol=1e-9)
        )
        speed = np.linalg.norm(np.gradient(d, t, axis=0), axis=1)
        assert speed.max() > 1.0, name  # a person's fast motion, not the shapes' 0.12 m/s
        assert np.ptp(d, axis=0).max() >= 0.25, name
        assert np.linalg.norm(d + START_BOX_M, axis=1).max() <= 0.55, name  # within the arm's reach


def test_motion_delay_finds_the_lag():
    t = np.arange(0.0, 4.0, 0.01)
    human = np.column_stack([0.1 * np.sin(2 * np.pi * t), np.zeros_like(t), 0.05 * np.cos(3 * t)])
    late = np.column_stack([np.interp(t - 0.05, t, human[:, i]) for i in range(3)])
    assert abs(motion_delay_s(t, human, late) - 0.05) <= 0.004
    assert np.isnan(motion_delay_s(t, np.zeros_like(human), late))


def _qp_cost(H, f, z):
    return 0.5 * z @ H @ z + f @ z


def test_box_qp_matches_daqp():
    daqp = pytest.importorskip("daqp")
    from services.robot.ik.box_qp import solve_box_qp

    rng = np.random.default_rng(1)
    for _ in range(300):
        J = rng.normal(size=(6, 7)) * rng.uniform(0.01, 1)
        H = J.T @ J + rng.uniform(1e-6, 1e-2) * np.eye(7)
        f = rng.normal(size=7) * rng.uniform(1e-4, 1)
        upper = rng.uniform(0, 1e-3, 7)
        lower = np.minimum(-rng.uniform(0, 1e-3, 7), upper)
        x, active = np.zeros(7), np.zeros(7, np.int8)
        assert solve_box_qp(H, f, lower, upper, x, active) > 0
        ref, _, exitflag, _ = daqp.solve(
            H, f, np.zeros((0, 7)), upper, lower, np.zeros(7, np.int32)
        )
        assert exitflag == 1
        assert np.all((x >= lower) & (x <= upper))
        assert _qp_cost(H, f, x) <= _qp_cost(H, f, np.asarray(ref)) + 1e-10
