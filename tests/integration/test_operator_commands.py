"""`teleop estop / reset / engage / disengage / release` against real robot and sync services
over a real router."""

import subprocess
import sys
import time
from pathlib import Path

from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import GripState, RobotState, RobotStatus, RobotTarget
from tests.waiting import wait_for

TELEOP = str(Path(sys.executable).with_name("teleop"))


KEYS = SessionKeys("clutch_cli")


def teleop(command: str, endpoint: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            TELEOP,
            command,
            "-m",
            "client",
            "-e",
            endpoint,
            "--no-multicast-scouting",
            "--session",
            KEYS.session,
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_estop_reset_and_the_clutch_on_a_real_robot(router_endpoint, zsession, tmp_path):
    statuses: list[
        RobotStatus
    ] = []  # list.append is atomic: the zenoh thread appends, the test reads
    Bus(zsession, "test").subscribe(
        KEYS.robot_state, RobotState, lambda m, _k: statuses.append(m.status)
    )
    with open(tmp_path / "robot.log", "w") as log:
        robot = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "services.robot",
                "-m",
                "client",
                "-e",
                router_endpoint,
                "--no-multicast-scouting",
                "--session",
                KEYS.session,
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            wait_for(lambda: statuses, 120, "the robot's first state")
            result = teleop("estop", router_endpoint)
            assert (
                result.returncode == 0 and "estop: the robot's status is ESTOP" in result.stderr
            ), result.stderr
            # seen independently of the command's own check (this session's states may lag a few ms)
            wait_for(
                lambda: statuses[-1] is RobotStatus.ESTOP,
                1,
                lambda: f"ESTOP in our states ({statuses[-1]})",
            )
            refused = teleop(
                "engage", router_endpoint, "--timeout", "1"
            )  # e-stopped, and no sync to follow
            assert (
                refused.returncode == 1 and "engage not confirmed within 1 s" in refused.stderr
            ), refused.stderr
            result = teleop("reset", router_endpoint)
            assert result.returncode == 0 and "no longer ESTOP" in result.stderr, result.stderr
            wait_for(
                lambda: statuses[-1] is RobotStatus.NOT_ENGAGED,
                1,  # reset leaves the robot disengaged
                lambda: f"NOT_ENGAGED in our states ({statuses[-1]})",
            )
            assert teleop("disengage", router_endpoint).returncode == 0
        finally:
            robot.terminate()
            robot.wait(timeout=20)
    lost = teleop("estop", router_endpoint, "--timeout", "1")
    assert lost.returncode == 1 and "hardware e-stop" in lost.stderr, lost.stderr


def test_a_nonpositive_timeout_is_refused():
    result = subprocess.run(
        [TELEOP, "estop", "--timeout", "0"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2 and "must be positive" in result.stderr


def service(name: str, endpoint: str, log_path) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            f"services.{name}",
            "-m",
            "client",
            "-e",
            endpoint,
            "--no-multicast-scouting",
            "--session",
            KEYS.session,
        ],
        stdout=open(log_path, "w"),
        stderr=subprocess.STDOUT,
    )


def test_release_opens_the_gripper_the_sync_holds_after_the_grasp_decisions_stopped(
    router_endpoint, zsession, tmp_path
):
    targets: list[RobotTarget] = []  # the sync publishes once it has the robot's pose
    bus = Bus(zsession, "test")
    bus.subscribe(KEYS.robot_target, RobotTarget, lambda m, _k: targets.append(m))
    procs = [
        service("robot", router_endpoint, tmp_path / "robot.log"),
        service("sync", router_endpoint, tmp_path / "sync.log"),
    ]
    try:
        wait_for(lambda: targets, 120, "the sync's targets")
        grip = bus.publisher(KEYS.grip, block=True)
        grip.put(
            GripState(session=KEYS.session, seq=0, source_ts_ns=1, probability=0.9, closed=True)
        )  # then nothing
        wait_for(lambda: targets[-1].gripper_closed, 5, "the target's gripper closed")
        time.sleep(
            1.0
        )  # the decisions have been stale for a second: the sync holds the gripper closed
        assert targets[-1].gripper_closed
        result = teleop("release", router_endpoint)
        assert result.returncode == 0 and "the sync commands the gripper open" in result.stderr, (
            result.stderr
        )
        time.sleep(0.5)
        assert not targets[-1].gripper_closed, "open until the next grasp decision"
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=20)
