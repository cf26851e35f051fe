"""`teleop status`: the board's report from messages, and the command against a real router and service."""

import json
import subprocess
import sys
import time
from pathlib import Path

from rich.console import Console

from schemas.keys import SessionKeys
from schemas.messages import GripState, LoopStats, RobotState, RobotStatus, ServiceStats
from common.health import is_fault
from teleop.status import STATS_STALE_S, StatusBoard, render
from tests.waiting import wait_for

TELEOP = str(Path(sys.executable).with_name("teleop"))
S = 1_000_000_000


def stats(service: str, counters: dict[str, int]) -> ServiceStats:
    loop = LoopStats(rate_hz=1000.0, period_p50_us=1000.0, jitter_p99_us=12.0, overruns=0, ticks=1000)
    return ServiceStats(session="b", seq=0, source_ts_ns=1, service=service, counters=counters, loops={"control": loop})


def robot_state(status: RobotStatus) -> RobotState:
    return RobotState(session="b", seq=0, source_ts_ns=1, measured_ts_ns=1, joint_positions_rad=[0.0] * 7,
                      ee_position_m=(0.4, 0.0, 0.4), ee_quaternion=(0.0, 1.0, 0.0, 0.0), gripper_width_m=0.08,
                      status=status, engaged=True)


def test_a_healthy_session_reports_no_problems():
    board = StatusBoard("b")
    board.on_alive("sync", True)
    board.on_stats(stats("sync", {"increments_received": 500, "dropped:teleop/b/cmd": 0}), 10 * S)
    board.on_robot_state(robot_state(RobotStatus.OK), 10 * S)
    board.on_grip(GripState(session="b", seq=0, source_ts_ns=1, probability=0.9, closed=True), 10 * S)
    report = board.report(10 * S + S // 2)
    assert report["problems"] == []
    assert report["services"]["sync"]["loops"]["control"]["rate_hz"] == 1000.0
    assert report["robot"]["status"] == "OK" and report["grip"]["closed"]


def test_problems_name_the_service_and_what_went_wrong():
    board = StatusBoard("b")
    board.on_alive("emg", True)
    board.on_stats(stats("emg", {"dropped:teleop/b/emg/raw": 3, "dropped_nonfinite": 0, "decisions": 40}), 10 * S)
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
    assert "emg" in text and "emg/raw=3" in text and "teleop/b/" not in text.split("emg: dropped")[0]
    assert "robot: no state received" in text and "emg: dropped:teleop/b/emg/raw = 3" in text


def run_status(endpoint: str, session: str, seconds: float = 2.0) -> subprocess.CompletedProcess:
    return subprocess.run([TELEOP, "status", "-m", "client", "-e", endpoint, "--no-multicast-scouting",
                           "--session", session, "--once", str(seconds), "--json"],
                          capture_output=True, text=True, timeout=60)


def test_status_of_a_real_service_shows_its_dropped_garbage_and_then_its_absence(router_endpoint, zsession):
    keys = SessionKeys("st")
    flags = ["-m", "client", "-e", router_endpoint, "--no-multicast-scouting", "--session", keys.session]
    emg = subprocess.Popen([TELEOP, "service", "emg", *flags], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: list(zsession.liveliness().get(keys.alive("emg"))), 120, "the emg service's token")
        for payload in (b"{not json", b'{"session": "st"}', b"\x00" * 10):
            zsession.put(keys.emg_raw, payload)
        result = run_status(router_endpoint, keys.session, seconds=2.5)
        assert result.returncode == 0, result.stderr
        report = json.loads(result.stdout)
        emg_report = report["services"]["emg"]
        assert emg_report["alive"] is True and emg_report["stats_age_s"] < STATS_STALE_S
        assert emg_report["fault_counters"] == {f"dropped:{keys.emg_raw}": 3}
        assert f"emg: dropped:{keys.emg_raw} = 3" in report["problems"]
        expected = subprocess.run([TELEOP, "status", *flags, "--once", "1.5", "--expect", "emg", "--expect", "robot"],
                                  capture_output=True, text=True, timeout=60)
        assert expected.returncode == 1 and "not alive and reporting within 1.5 s: robot" in expected.stderr
    finally:
        emg.terminate()
        emg.wait(timeout=20)
    result = run_status(router_endpoint, keys.session, seconds=1.0)
    assert result.returncode == 1
    assert "no service of session 'st' answered within 1 s" in result.stderr


def test_json_or_expect_without_once_is_refused():
    for flags in (["--json"], ["--expect", "emg"]):
        result = subprocess.run([TELEOP, "status", *flags], capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and f"{flags[0]} needs --once" in result.stderr


def test_faults_are_told_from_link_quality_by_the_words_of_a_counter():
    faults = ["dropped:teleop/s/emg/raw", "dropped_nonfinite", "non_finite", "models_rejected", "grip_stale_episodes",
              "malformed_imu", "rezeros_refused", "targets_rejected"]
    not_faults = ["paired_interpolated", "increments_late", "bt_lost_upper", "frames_lost", "received:teleop/s/grip",
                  "translated", "decisions"]
    assert [c for c in faults if not is_fault(c)] == []
    assert [c for c in not_faults if is_fault(c)] == []


def test_an_empty_board_says_where_to_look():
    assert StatusBoard("nobody").report(0)["problems"] == [
        "no service of session 'nobody' seen: is the router reachable (-e) and the session id right (--session)?"]
