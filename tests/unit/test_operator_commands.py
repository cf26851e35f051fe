"""What confirms each of `teleop estop / reset / engage / disengage / release`."""

from schemas.messages import CommandKind, RobotState, RobotStatus, RobotTarget
from teleop.operator_commands import confirmed


def state(status: RobotStatus, engaged: bool) -> RobotState:
    return RobotState(
        session="s",
        seq=0,
        source_ts_ns=1,
        measured_ts_ns=1,
        joint_positions_rad=[0.0] * 7,
        ee_position_m=(0.4, 0.0, 0.4),
        ee_quaternion=(0.0, 1.0, 0.0, 0.0),
        gripper_width_m=0.08,
        status=status,
        engaged=engaged,
    )


def test_what_confirms_each_command():
    estopped, holding, following = (
        state(RobotStatus.ESTOP, False),
        state(RobotStatus.NOT_ENGAGED, False),
        state(RobotStatus.OK, True),
    )
    assert [confirmed(CommandKind.ESTOP, s) for s in (estopped, holding, following)] == [
        True,
        False,
        False,
    ]
    assert [confirmed(CommandKind.RESET, s) for s in (estopped, holding, following)] == [
        False,
        True,
        True,
    ]
    assert [confirmed(CommandKind.ENGAGE, s) for s in (estopped, holding, following)] == [
        False,
        False,
        True,
    ]
    assert [confirmed(CommandKind.DISENGAGE, s) for s in (estopped, holding, following)] == [
        True,
        True,
        False,
    ]
    targets = [
        RobotTarget(
            session="s",
            seq=0,
            source_ts_ns=1,
            position_m=(0.4, 0.0, 0.4),
            quaternion=(0.0, 1.0, 0.0, 0.0),
            gripper_closed=closed,
            engaged=False,
        )
        for closed in (True, False)
    ]
    assert [confirmed(CommandKind.RELEASE, t) for t in targets] == [False, True]
