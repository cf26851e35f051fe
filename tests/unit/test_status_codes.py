"""Each service's status code from its pure logic."""

from schemas.messages import Band, Command, CommandKind, RobotStatus
from schemas.status import FAULTS, EmgStatus, KinematicsStatus, SyncStatus, is_fault_status
from services.kinematics.node import COUNTERS as KINEMATICS_COUNTERS
from services.kinematics.params import KinematicsParams
from services.kinematics.status import kinematics_status
from services.sync.node import COUNTERS as SYNC_COUNTERS
from services.sync.smoother import make_smoother
from services.sync.synchroniser import Synchroniser
from tests.unit.test_sync_synchroniser import MS, Clock, command, line, robot_state


def test_sync_status_follows_the_clutch_and_the_increments():
    sync = Synchroniser(make_smoother("paper"))
    clock = Clock(sync)
    assert sync.status(clock.now) is SyncStatus.WAITING
    sync.set_robot_state(robot_state())
    clock.run(4)
    assert sync.status(clock.now) is SyncStatus.DISENGAGED
    increments = line(20)
    clock.deliver(increments[:2])
    engage = Command(
        session="t", seq=0, source_ts_ns=increments[4].source_ts_ns, kind=CommandKind.ENGAGE
    )
    sync.push_command(engage, clock.now)  # given after the increments delivered so far were sampled
    clock.run(4)
    assert sync.status(clock.now) is SyncStatus.ENGAGING, "engaged, no increment sampled since"
    clock.deliver(increments[2:])
    assert sync.status(clock.now) is SyncStatus.FOLLOWING
    clock.run(200)
    assert sync.status(clock.now) is SyncStatus.HOLDING, "no increment for 0.2 s"
    sync.push_command(command(CommandKind.ESTOP), clock.now)
    clock.run(4)
    assert sync.status(clock.now) is SyncStatus.ESTOP
    clock.deliver([increments[3], increments[1]])  # a duplicate, out of order
    assert [k for k in sync.counters() if SYNC_COUNTERS.kind(k) is None] == [], (
        "every counter is declared"
    )


def test_kinematics_status_from_calibration_to_tracking_and_stale():
    pipeline = KinematicsParams(calibration_s=0.1).pipeline()
    assert kinematics_status(pipeline, receiving=False) is KinematicsStatus.NOT_CALIBRATED
    q, t = (1.0, 0.0, 0.0, 0.0), 1_700_000_000_000_000_000
    pipeline.add_sample(Band.UPPER, t, q)
    assert kinematics_status(pipeline, receiving=True) is KinematicsStatus.CALIBRATING
    for i in range(1, 12):
        pipeline.add_sample(Band.UPPER, t + i * 20 * MS, q)
        pipeline.add_sample(Band.FOREARM, t + i * 20 * MS, q)
    assert kinematics_status(pipeline, receiving=True) is KinematicsStatus.TRACKING
    pipeline.request_rezero()
    assert kinematics_status(pipeline, receiving=True) is KinematicsStatus.REZEROING
    assert kinematics_status(pipeline, receiving=False) is KinematicsStatus.STALE_INPUT
    pipeline.add_sample(Band.FOREARM, t, (2.0, 0.0, 0.0, 0.0))  # unusable, and old
    pipeline.add_sample(Band.UPPER, t, q)
    counters = {**pipeline.counters(), "published": 0, "dropped_wrong_band": 0, "dropped_future": 0}
    assert [k for k in counters if KINEMATICS_COUNTERS.kind(k) is None] == [], (
        "every counter is declared"
    )


def test_a_fault_is_a_fault_of_its_own_enum_not_an_equal_number():
    # EmgStatus.STALE == 3 == SyncStatus.FOLLOWING == RobotStatus.WORKSPACE_LIMIT as ints
    assert EmgStatus.STALE in FAULTS and is_fault_status("emg", "STALE")
    assert SyncStatus.FOLLOWING not in FAULTS and not is_fault_status("sync", "FOLLOWING")
    for healthy in (RobotStatus.WORKSPACE_LIMIT, RobotStatus.SINGULARITY_SLOWDOWN):
        assert healthy not in FAULTS, healthy
    assert RobotStatus.JOINT_LIMIT not in FAULTS and SyncStatus.ESTOP in FAULTS
    assert 3 not in FAULTS  # a bare number is no status code
