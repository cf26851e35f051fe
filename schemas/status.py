"""The status code of each service, reported in its ServiceStats (``status``: the member's name).

Like the robot's :class:`~schemas.messages.RobotStatus` (MoveIt Servo's codes), each service says
what it is doing in a word of its own kind; :data:`FAULTS` names the codes that mean something went
wrong (``teleop status`` lists them as problems, the viewer's health log logs them), as opposed to
a state a person expects (waiting, disengaged, a limit respected).
"""

from __future__ import annotations

from enum import IntEnum

from schemas.messages import RobotStatus


class SyncStatus(IntEnum):
    """What the synchroniser does with the robot's target."""

    WAITING = 0  # no robot state yet: nothing to hold or to engage from
    DISENGAGED = 1  # clutch open: the target holds, the operator moves freely
    ENGAGING = 2  # ENGAGE received: waiting for a robot pose to latch or an increment to reference
    FOLLOWING = 3  # engaged, increments arriving: the target follows the arm
    HOLDING = 4  # engaged, no increment lately: the target holds where it is
    ESTOP = 5  # emergency stop latched: ENGAGE refused until RESET


class KinematicsStatus(IntEnum):
    """Where the kinematics pipeline is between the bands' samples and the arm increments."""

    NOT_CALIBRATED = 0  # no sample yet (or no band alignment): nothing published
    CALIBRATING = 1  # averaging the reference pose (start-up or a CALIBRATE command)
    TRACKING = 2  # publishing increments
    REZEROING = 3  # averaging the reference pose of a re-zero; increments keep coming
    STALE_INPUT = 4  # calibrated, but no band sample lately


class EmgStatus(IntEnum):
    """The grasp recogniser's state."""

    NO_MODEL = 0  # no model yet: no decision published, the gripper stays open
    CALIBRATING = 1  # collecting or training on the stream calibration's plan
    DECIDING = 2  # publishing grasp decisions
    STALE = 3  # a model, but no EMG frame lately: no decisions


class IngestStatus(IntEnum):
    """The input device's state (the real bands' ingest and the virtual operator alike)."""

    WAITING = 0  # waiting for the services named by --wait-for
    CONNECTING = 1  # opening the device
    STREAMING = 2  # publishing its samples
    FINISHED = 3  # the device ended (a replay played out, --duration reached)
    FAILED = 4  # the device could not be opened


class ViewerStatus(IntEnum):
    """The viewer's state."""

    WAITING = 0  # nothing received from the session yet
    LOGGING = 1  # logging messages to rerun


#: Each service's status enum, by the name it publishes its stats under.
STATUS_OF: dict[str, type[IntEnum]] = {
    "robot": RobotStatus,
    "sync": SyncStatus,
    "kinematics": KinematicsStatus,
    "emg": EmgStatus,
    "ingest": IngestStatus,
    "viewer": ViewerStatus,
}


class StatusCodes(frozenset):
    """A set of status codes of several enums, by enum and member: the members of two IntEnums
    with one value are equal as ints (EmgStatus.STALE == SyncStatus.FOLLOWING == 3), so a plain
    frozenset finds SyncStatus.FOLLOWING or RobotStatus.WORKSPACE_LIMIT among the faults."""

    def __contains__(self, member: object) -> bool:
        return any(member is code for code in self)  # enum members are singletons


#: Status codes that are a fault rather than a state a person expects.
FAULTS: StatusCodes = StatusCodes(
    {
        RobotStatus.STALE_TARGET,
        RobotStatus.INVALID_TARGET,
        RobotStatus.ESTOP,
        RobotStatus.ROBOT_FAULT,
        SyncStatus.ESTOP,
        KinematicsStatus.STALE_INPUT,
        EmgStatus.STALE,
        IngestStatus.FAILED,
    }
)


def is_fault_status(service: str, status: str) -> bool:
    """Whether ``status`` (a member name, as in ServiceStats) of ``service`` is a fault."""
    enum = STATUS_OF.get(service)
    member = getattr(enum, status, None) if enum is not None and status else None
    return member in FAULTS
