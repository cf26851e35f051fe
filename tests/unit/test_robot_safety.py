"""Target governor (services/robot/safety.py): every safety behaviour triggered on purpose.

The governor is pure logic; here the IK is taken as perfect (the achieved pose is the commanded
one), so what is checked is the commanded TCP pose itself.
"""

import math

import numpy as np
import pinocchio as pin
import pytest

from schemas.messages import CommandKind, RobotStatus, RobotTarget
from services.robot.motion import AchievedPose
from services.robot.params import CONTROL_PERIOD_S, RobotParams
from services.robot.safety import TargetGovernor, TargetStream

DT = CONTROL_PERIOD_S
START = np.array([0.307, 0.0, 0.487])
DOWN = np.diag([1.0, -1.0, -1.0])  # TCP z pointing down, as at home
DOWN_WXYZ = (0.0, 1.0, 0.0, 0.0)


def target(position, engaged=True, quaternion=DOWN_WXYZ, gripper_closed=False, seq=0):
    return RobotTarget(
        session="t",
        seq=seq,
        source_ts_ns=1000 + seq,
        position_m=tuple(position),
        quaternion=quaternion,
        gripper_closed=gripper_closed,
        engaged=engaged,
    )


class Harness:
    """A governor whose IK is perfect, with a clock; records every commanded position."""

    def __init__(self, params=None):
        self.params = params or RobotParams()
        self.gov = TargetGovernor(self.params, START, DOWN)
        self.now = 0.0
        self.positions = [START.copy()]
        self.statuses = []
        self.out = None

    def run(self, ticks, target_msg=None):
        """``ticks`` control periods; ``target_msg`` is re-sent (as a new message) every tick."""
        for _ in range(ticks):
            if target_msg is not None:
                self.gov.receive(target_msg, self.now)
            self.out = self.gov.update(
                self.now, AchievedPose(self.gov.pose.position, self.gov.pose.rotation)
            )
            self.positions.append(self.out.position.copy())
            self.statuses.append(self.out.status)
            self.now += DT
        return self.out

    @property
    def position(self):
        return self.positions[-1]

    def steps(self):
        return np.linalg.norm(np.diff(np.array(self.positions), axis=0), axis=1)


def test_startup_guard_holds_until_an_engaged_target_arrives():
    h = Harness()
    h.run(200)
    assert h.out.status is RobotStatus.NOT_ENGAGED and not h.out.engaged
    h.run(200, target(START + [0.05, 0, 0], engaged=False))
    assert np.allclose(h.position, START) and h.out.status is RobotStatus.NOT_ENGAGED
    h.run(400, target(START + [0.05, 0, 0]))
    assert h.out.engaged and np.linalg.norm(h.position - (START + [0.05, 0, 0])) < 1e-6
    assert h.out.status is RobotStatus.OK


def test_a_restarted_robot_does_not_follow_the_engagement_it_finds_until_a_fresh_engage():
    h = Harness()
    h.gov.require_fresh_engage()  # what the robot service does at start-up
    stale = START + [0.2, -0.1, 0.05]  # where the previous robot process's arm was
    h.run(300, target(stale))
    assert (
        np.array_equal(h.position, START)
        and h.out.status is RobotStatus.NOT_ENGAGED
        and not h.out.engaged
    )
    h.gov.command(CommandKind.ENGAGE)  # the publisher may not have re-engaged yet: not enough
    h.run(300, target(stale))
    assert np.array_equal(h.position, START) and h.out.status is RobotStatus.NOT_ENGAGED
    fresh = START + [0.03, 0.0, 0.0]
    h.run(10, target(fresh, engaged=False))  # the publisher opened its clutch ...
    assert np.array_equal(h.position, START)
    h.run(400, target(fresh))  # ... and engaged again, from this arm's pose
    assert (
        h.out.engaged
        and h.out.status is RobotStatus.OK
        and np.linalg.norm(h.position - fresh) < 1e-9
    )


def _stamped(seq, publish_ns, source_ns, engaged=True):
    return RobotTarget(
        session="t",
        seq=seq,
        source_ts_ns=source_ns,
        publish_ts_ns=publish_ns,
        position_m=tuple(START),
        quaternion=DOWN_WXYZ,
        gripper_closed=False,
        engaged=engaged,
    )


def test_out_of_order_and_duplicate_targets_are_dropped_and_a_restarted_publisher_is_not():
    stream = TargetStream(RobotParams())
    now = 10**18
    assert stream.check(_stamped(10, now, now), now) is None
    assert stream.check(_stamped(10, now, now), now + 1000) == "out_of_order"  # duplicate
    assert (
        stream.check(_stamped(9, now - 1000, now - 1000), now + 2000) == "out_of_order"
    )  # reordered
    assert stream.check(_stamped(11, now + 1000, now + 1000), now + 3000) is None
    assert (
        stream.check(_stamped(0, now + 2000, now + 2000), now + 4000) is None
    )  # new publisher process
    assert stream.check(_stamped(1, now + 3000, now + 3000), now + 5000) is None
    assert stream.counts == {"out_of_order": 2}
    assert stream.counters()["targets_dropped_out_of_order"] == 2


def test_stale_targets_are_dropped_by_publish_time_and_engaged_ones_by_source_time():
    p = RobotParams(target_max_age_s=0.1, target_max_source_age_s=1.0)
    stream = TargetStream(p)
    now = 10**18
    assert (
        stream.check(_stamped(1, now - 150_000_000, now - 150_000_000), now) == "stale"
    )  # replayed / held up
    assert stream.check(_stamped(2, now - 50_000_000, now - 1_200_000_000), now) == "stale_source"
    # a disengaged target moves nothing (and carries the engage edge), a source of 0 means none
    assert stream.check(_stamped(3, now, now - 5_000_000_000, engaged=False), now) is None
    assert stream.check(_stamped(4, now, 0), now) is None
    assert (
        stream.check(_stamped(5, now - 50_000_000, now - 900_000_000), now) is None
    )  # within both
    assert (
        stream.check(_stamped(6, 0, now), now) == "stale"
    )  # no publish time: never stamped by a bus
    assert stream.counters() == {
        "targets_dropped_out_of_order": 0,
        "targets_dropped_stale": 2,
        "targets_dropped_stale_source": 1,
    }


def test_targets_that_keep_being_dropped_end_in_stale_target():
    p = RobotParams()
    h, stream = Harness(p), TargetStream(p)
    now_ns = 10**18
    goal = START + [0.05, 0.0, 0.0]
    for k in range(300):  # fresh targets: followed
        msg = _stamped(k, now_ns, now_ns)
        if stream.check(msg, now_ns) is None:
            h.gov.receive(msg.model_copy(update={"position_m": tuple(goal)}), h.now)
        h.run(1)
        now_ns += 1_000_000
    assert h.out.status is not RobotStatus.STALE_TARGET and h.out.engaged
    for k in range(300):  # the publisher's stream is replayed: every target arrives too late
        msg = _stamped(300 + k, now_ns - 500_000_000, now_ns - 500_000_000)
        assert stream.check(msg, now_ns) == "stale"
        h.run(1)
        now_ns += 1_000_000
    assert h.out.status is RobotStatus.STALE_TARGET and stream.counts["stale"] == 300


def test_a_target_jump_moves_the_pose_within_speed_and_acceleration_limits():
    p = RobotParams()
    h = Harness(p)
    goal = START + [0.3, 0.2, -0.1]  # inside the box, 37 cm away
    h.run(1500, target(goal))
    steps = h.steps()
    assert steps.max() <= p.ee_speed_limit_m_s * DT + 1e-12
    velocity = np.diff(np.array(h.positions), axis=0) / DT
    assert (
        np.linalg.norm(np.diff(velocity, axis=0), axis=1).max() <= p.ee_accel_limit_m_s2 * DT + 1e-9
    )
    assert steps[0] <= p.ee_accel_limit_m_s2 * DT * DT + 1e-12  # starts from rest: no jump
    distance = np.linalg.norm(np.array(h.positions) - goal, axis=1)
    assert np.linalg.norm(h.position - goal) < 1e-9
    assert np.all(np.diff(distance) <= 1e-6), "overshoot"
    assert RobotStatus.SPEED_LIMITED in h.statuses[:100]
    assert h.out.status is RobotStatus.OK


def test_orientation_moves_within_the_angular_speed_limit():
    p = RobotParams()
    h = Harness(p)
    goal_rotation = pin.exp3(np.array([0.0, 0.0, 1.5])) @ DOWN
    quat = pin.Quaternion(goal_rotation)
    h.run(2000, target(START, quaternion=(quat.w, quat.x, quat.y, quat.z)))
    assert np.allclose(h.gov.pose.rotation, goal_rotation, atol=1e-6)
    # the angle travelled per tick never exceeds ω_max·dt (angles from the recorded orientations
    # are not kept, so check on a replay)
    h2 = Harness(p)
    previous = DOWN
    for _ in range(600):
        h2.run(1, target(START, quaternion=(quat.w, quat.x, quat.y, quat.z)))
        step = np.linalg.norm(pin.log3(h2.gov.pose.rotation @ previous.T))
        assert step <= p.ee_angular_speed_limit_rad_s * DT + 1e-9
        previous = h2.gov.pose.rotation.copy()


def test_workspace_box_clips_the_target():
    p = RobotParams()
    h = Harness(p)
    h.run(2000, target([1.5, -2.0, -0.3]))  # far outside on three axes, but a valid target
    corner = np.array([p.workspace_max_m[0], p.workspace_min_m[1], p.workspace_min_m[2]])
    assert np.linalg.norm(h.position - corner) < 1e-9
    lo, hi = np.array(p.workspace_min_m), np.array(p.workspace_max_m)
    slack = (
        p.ee_accel_limit_m_s2 * CONTROL_PERIOD_S**2
    )  # one tick's discretisation: 13 µm at 13 m/s²
    assert all(((q >= lo - slack) & (q <= hi + slack)).all() for q in h.positions)
    assert h.out.status is RobotStatus.WORKSPACE_LIMIT


def test_clutch_open_brakes_to_a_hold_and_reengage_resumes_without_a_jump():
    p = RobotParams()
    h = Harness(p)
    far = START + [0.4, 0.3, 0.2]
    h.run(300, target(far))  # moving at full speed now
    speed = np.linalg.norm(h.positions[-1] - h.positions[-2]) / DT
    assert speed > 0.5
    n0 = len(h.positions)
    h.run(500, target(far, engaged=False))
    assert h.out.status is RobotStatus.NOT_ENGAGED and not h.out.engaged
    braking = h.steps()[n0 - 1 :]
    assert np.all(np.diff(braking) <= 1e-12), "speed must only decrease while braking"
    assert np.all(np.abs(np.diff(braking)) <= p.stop_decel_m_s2 * DT * DT + 1e-12)
    stop_distance = np.linalg.norm(h.position - h.positions[n0 - 1])
    assert stop_distance <= speed**2 / (2 * p.stop_decel_m_s2) + 1e-3
    held = h.position.copy()
    h.run(300, target(START + [-0.1, -0.3, 0.0], engaged=False))
    assert np.array_equal(h.position, held), "must hold while the clutch is open"
    n1 = len(h.positions)
    h.run(600, target(START + [-0.1, -0.3, 0.0]))  # re-engage 30+ cm away
    assert h.steps()[n1 - 1] <= p.ee_accel_limit_m_s2 * DT * DT + 1e-12
    assert h.steps()[n1 - 1 :].max() <= p.ee_speed_limit_m_s * DT + 1e-12


def test_stale_targets_decelerate_to_a_hold_and_fresh_ones_resume():
    p = RobotParams()
    h = Harness(p)
    h.run(250, target(START + [0.0, 0.5, 0.0]))
    moving_at = len(h.positions)
    h.run(int(p.stale_timeout_s / DT) - 5)  # no new target, but not stale yet: still following
    assert h.out.status is not RobotStatus.STALE_TARGET
    h.run(400)
    assert h.out.status is RobotStatus.STALE_TARGET
    steps = h.steps()[moving_at:]
    assert steps[-50:].max() == 0.0, "must come to a hold"
    assert (
        np.abs(np.diff(steps)).max()
        <= max(p.stop_decel_m_s2, p.ee_accel_limit_m_s2) * DT * DT + 1e-12
    )
    h.run(100, target(START + [0.0, 0.5, 0.0]))
    assert h.out.status is not RobotStatus.STALE_TARGET and h.steps()[-1] > 0


def test_estop_latches_and_reset_leaves_the_robot_disengaged():
    h = Harness()
    goal = START + [0.2, 0.0, 0.0]
    h.run(100, target(goal))
    h.gov.command(CommandKind.ESTOP)
    h.run(1, target(goal))
    stopped = h.position.copy()
    h.run(500, target(goal))
    assert h.out.status is RobotStatus.ESTOP and np.array_equal(h.position, stopped)
    h.gov.command(CommandKind.ENGAGE)  # refused while latched
    h.run(100, target(goal))
    assert h.out.status is RobotStatus.ESTOP and np.array_equal(h.position, stopped)
    h.gov.command(CommandKind.RESET)
    h.run(300, target(goal))  # still engaged targets: not enough after a reset
    assert h.out.status is RobotStatus.NOT_ENGAGED and np.array_equal(h.position, stopped)
    h.run(10, target(goal, engaged=False))
    h.run(500, target(goal))  # rising edge of engaged
    assert h.out.status is RobotStatus.OK and np.linalg.norm(h.position - goal) < 1e-9


def test_engage_command_rearms_after_a_reset():
    h = Harness()
    h.gov.command(CommandKind.ESTOP)
    h.gov.command(CommandKind.RESET)
    h.run(50, target(START + [0.05, 0, 0]))
    assert h.out.status is RobotStatus.NOT_ENGAGED
    h.gov.command(CommandKind.ENGAGE)
    h.run(400, target(START + [0.05, 0, 0]))
    assert (
        h.out.status is RobotStatus.OK
        and np.linalg.norm(h.position - (START + [0.05, 0, 0])) < 1e-9
    )


def test_release_opens_the_gripper_while_holding_but_not_under_an_estop():
    h = Harness()
    h.run(50, target(START, gripper_closed=True))
    assert h.out.gripper_closed
    h.run(50, target(START, engaged=False, gripper_closed=True))  # disengaged: the gripper holds
    assert h.out.gripper_closed and h.out.status is RobotStatus.NOT_ENGAGED
    h.gov.command(CommandKind.ESTOP)
    h.gov.command(CommandKind.RELEASE)
    h.run(10, target(START, engaged=False, gripper_closed=True))
    assert h.out.gripper_closed, "an e-stop moves nothing, the fingers included"
    h.gov.command(CommandKind.RESET)
    h.gov.command(CommandKind.RELEASE)
    h.run(10, target(START, engaged=False, gripper_closed=True))
    assert not h.out.gripper_closed, "the explicit release acts while the robot holds"


@pytest.mark.parametrize(
    "bad",
    [
        dict(position_m=(math.nan, 0.0, 0.5)),
        dict(position_m=(0.3, math.inf, 0.5)),
        dict(position_m=(10.0, 0.0, 0.5)),  # beyond max_target_distance_m: nonsense, not a clip
        dict(quaternion=(0.5, 0.0, 0.0, 0.0)),
        dict(quaternion=(math.nan, 1.0, 0.0, 0.0)),
    ],
)
def test_invalid_targets_are_rejected_and_never_used(bad):
    h = Harness()
    good = START + [0.05, 0.0, 0.0]
    h.run(400, target(good))
    fields = dict(target(good).model_dump(), **bad)
    invalid = RobotTarget.model_construct(**fields)  # bypass validation, as a buggy sender would
    assert h.gov.receive(invalid, h.now) is False
    h.run(500)
    assert h.out.status is RobotStatus.INVALID_TARGET
    assert np.all(np.isfinite(h.positions))
    assert np.linalg.norm(h.position - good) < 1e-9, "the last valid target stays in use"
    h.run(10, target(good))
    assert h.out.status is RobotStatus.OK


def test_most_severe_status_wins():
    h = Harness()
    h.run(10, target([1.5, 0.0, 0.5]))
    assert (
        h.out.status is RobotStatus.WORKSPACE_LIMIT
    )  # also lagging (SPEED_LIMITED < WORKSPACE_LIMIT)
    nan_target = RobotTarget.model_construct(
        **dict(target(START).model_dump(), position_m=(math.nan, 0, 0))
    )
    h.gov.receive(nan_target, h.now)
    h.run(200)
    assert h.out.status is RobotStatus.INVALID_TARGET  # stale too, INVALID is more severe
    h.gov.command(CommandKind.ESTOP)
    h.run(1)
    assert h.out.status is RobotStatus.ESTOP


def test_anti_windup_continues_from_what_the_robot_achieved():
    p = RobotParams()
    gov = TargetGovernor(p, START, DOWN)
    stuck = AchievedPose(START.copy(), DOWN, limited=True)  # an IK that cannot move
    for k in range(300):
        gov.receive(target(START + [0.3, 0, 0]), k * DT)
        out = gov.update(k * DT, stuck)
        # never more than one step ahead of where the robot is
        assert np.linalg.norm(out.position - START) <= p.ee_speed_limit_m_s * DT + 1e-12
    out = gov.update(300 * DT, AchievedPose(START.copy(), DOWN))  # freed
    assert np.linalg.norm(out.position - START) <= 2 * p.ee_speed_limit_m_s * DT + 1e-12, (
        "no lunge when freed"
    )
