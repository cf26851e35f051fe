"""`teleop status`: the board's report from messages."""

from rich.console import Console

from common.bus import BUS_COUNTERS
from common.device_node import COUNTERS as DEVICE_NODE_COUNTERS
from schemas.messages import (
    CounterKind,
    GripState,
    LoopStats,
    RobotState,
    RobotStatus,
    ServiceStats,
)
from services.emg.node import COUNTERS as EMG_COUNTERS
from services.ingest.devices.myo import MyoDevice
from services.kinematics.node import COUNTERS as KINEMATICS_COUNTERS
from services.sync.node import COUNTERS as SYNC_COUNTERS
from sim.virtual import VirtualOperator
from teleop.status import STATS_STALE_S, StatusBoard, render

S = 1_000_000_000


#: What the services declare, together (the robot's: tests/integration/test_robot_node.py).
DECLARED = (
    BUS_COUNTERS
    + DEVICE_NODE_COUNTERS
    + EMG_COUNTERS
    + KINEMATICS_COUNTERS
    + SYNC_COUNTERS
    + MyoDevice.COUNTERS
    + VirtualOperator.COUNTERS
)


def stats(service: str, counters: dict[str, int], status: str = "") -> ServiceStats:
    """As the service publishes them: each counter's declared kind beside it."""
    loop = LoopStats(
        rate_hz=1000.0, period_p50_us=1000.0, jitter_p99_us=12.0, overruns=0, ticks=1000
    )
    kinds = {
        k: kind for k in counters if (kind := DECLARED.kind(k)) not in (None, CounterKind.COUNT)
    }
    return ServiceStats(
        session="b",
        seq=0,
        source_ts_ns=1,
        service=service,
        counters=counters,
        counter_kinds=kinds,
        loops={"control": loop},
        status=status,
    )


def robot_state(status: RobotStatus) -> RobotState:
    return RobotState(
        session="b",
        seq=0,
        source_ts_ns=1,
        measured_ts_ns=1,
        joint_positions_rad=[0.0] * 7,
        ee_position_m=(0.4, 0.0, 0.4),
        ee_quaternion=(0.0, 1.0, 0.0, 0.0),
        gripper_width_m=0.08,
        status=status,
        engaged=True,
    )


def test_a_healthy_session_reports_no_problems():
    board = StatusBoard("b")
    board.on_alive("sync", True)
    board.on_stats(stats("sync", {"increments_received": 500, "dropped:teleop/b/cmd": 0}), 10 * S)
    board.on_robot_state(robot_state(RobotStatus.OK), 10 * S)
    board.on_grip(
        GripState(session="b", seq=0, source_ts_ns=1, probability=0.9, closed=True), 10 * S
    )
    report = board.report(10 * S + S // 2)
    assert report["problems"] == []
    assert report["services"]["sync"]["loops"]["control"]["rate_hz"] == 1000.0
    assert report["robot"]["status"] == "OK" and report["grip"]["closed"]


def test_problems_name_the_service_and_what_went_wrong():
    board = StatusBoard("b")
    board.on_alive("emg", True)
    board.on_stats(
        stats("emg", {"dropped:teleop/b/emg/raw": 3, "dropped_nonfinite": 0, "decisions": 40}),
        10 * S,
    )
    board.on_alive("kinematics", True)
    board.on_stats(stats("kinematics", {}), 10 * S)
    board.on_alive("ingest", False)
    board.on_alive("sync", True)  # token, never any stats
    board.on_robot_state(robot_state(RobotStatus.STALE_TARGET), 10 * S)
    now = 10 * S + int((STATS_STALE_S - 1) * S)
    assert board.report(now)["problems"] == [
        "emg: dropped:teleop/b/emg/raw = 3",
        "ingest: not alive (its liveliness token is gone)",
        "sync: alive but no stats yet",
        "robot: no state for 2.0 s",
    ]
    board.on_robot_state(robot_state(RobotStatus.STALE_TARGET), now + 2 * S)
    problems = board.report(now + 2 * S + S // 10)["problems"]
    assert "robot: STALE_TARGET" in problems
    assert "kinematics: no stats for 4.1 s" in problems and "emg: no stats for 4.1 s" in problems


def test_render_shows_every_service_and_the_problems():
    board = StatusBoard("b")
    board.on_alive("emg", True)
    board.on_stats(stats("emg", {"dropped:teleop/b/emg/raw": 3}), 0)
    console = Console(record=True, width=160)
    console.print(render(board.report(S)))
    text = console.export_text()
    assert (
        "emg" in text and "emg/raw=3" in text and "teleop/b/" not in text.split("emg: dropped")[0]
    )
    assert "robot: no state received" in text and "emg: dropped:teleop/b/emg/raw = 3" in text


def test_faults_are_told_from_link_quality_by_their_declarations():
    faults = [
        "dropped:teleop/s/emg/raw",
        "dropped_nonfinite",
        "non_finite",
        "models_rejected",
        "grip_stale_episodes",
        "myo_forearm_malformed_imu",
        "rezeros_refused",
        "dropped_stale_upper",
        "impair_send_errors:teleop/s/grip",
    ]
    links = [
        "paired_interpolated",
        "increments_late",
        "bt_lost_upper",
        "frames_lost",
        "myo_upper_drops",
        "impair_lost:teleop/s/imu/upper",
    ]
    counts = [
        "received:teleop/s/grip",
        "decisions",
        "increments_received",
        "published_emg",
        "myo_upper_battery_pct",
    ]
    assert {c: DECLARED.kind(c) for c in faults + links + counts} == {
        **dict.fromkeys(faults, CounterKind.FAULT),
        **dict.fromkeys(links, CounterKind.LINK),
        **dict.fromkeys(counts, CounterKind.COUNT),
    }
    assert DECLARED.kind("translated") is None  # nobody declared it


def test_a_counter_counts_as_a_fault_by_its_declaration_not_its_name():
    board = StatusBoard("b")
    board.on_alive("x", True)
    board.on_stats(
        ServiceStats(
            session="b",
            seq=0,
            source_ts_ns=1,
            service="x",
            counters={"dropped_harmless": 4, "oddly_named": 2},
            counter_kinds={"oddly_named": CounterKind.FAULT},
        ),
        10 * S,
    )
    report = board.report(10 * S)
    assert report["services"]["x"]["fault_counters"] == {"oddly_named": 2}
    assert report["problems"] == ["x: oddly_named = 2"]
    console = Console(record=True, width=160)
    console.print(render(report))
    assert "oddly_named=2" in console.export_text()


def test_a_service_status_is_shown_and_a_fault_status_is_a_problem():
    board = StatusBoard("b")
    for service, status in (("sync", "ESTOP"), ("kinematics", "TRACKING"), ("emg", "STALE")):
        board.on_alive(service, True)
        board.on_stats(stats(service, {}, status), 10 * S)
    report = board.report(10 * S)
    assert {n: (s["status"], s["status_fault"]) for n, s in report["services"].items()} == {
        "emg": ("STALE", True),
        "kinematics": ("TRACKING", False),
        "sync": ("ESTOP", True),
    }
    assert report["problems"] == ["emg: STALE", "sync: ESTOP"]
    console = Console(record=True, width=160)
    console.print(render(report))
    text = console.export_text()
    assert "TRACKING" in text and "ESTOP" in text


def test_an_empty_board_says_where_to_look():
    assert StatusBoard("nobody").report(0)["problems"] == [
        "no service of session 'nobody' seen: is the router "
        "reachable (-e) and the session id right (--session)?"
    ]
