"""The robot service as a real process, over a real zenoh router, driven by a real zenoh client."""

import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import (
    Command,
    CommandKind,
    RobotState,
    RobotStatus,
    RobotTarget,
    ServiceStats,
)
from tests.franky_sim import BACKENDS, robot_backend_args
from tests.waiting import wait_for

pytestmark = pytest.mark.integration
SESSION = "robot_node_test"


@pytest.fixture(params=BACKENDS)
def robot_process(request, router_endpoint, tmp_path):
    """The robot service on each backend (franka: against a franky-sim FR3 over loopback)."""
    with robot_backend_args(request.param, tmp_path) as backend:
        log = open(
            tmp_path / "robot.log", "w+"
        )  # a file, not a pipe: a full pipe would block the node
        proc = subprocess.Popen(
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
                SESSION,
                *backend,
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            text=True,
        )
        proc.log_path = tmp_path / "robot.log"
        yield proc
        log.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


def test_node_drives_the_tcp_5cm_and_survives_garbage(robot_process, zsession):
    keys = SessionKeys(SESSION)
    bus = Bus(zsession, "test")
    lock = threading.Lock()
    states: list[RobotState] = []
    stats: list[ServiceStats] = []

    def on_state(msg, _key):
        with lock:
            states.append(msg)

    bus.subscribe(keys.robot_state, RobotState, on_state)
    bus.subscribe(keys.stats("robot"), ServiceStats, lambda m, _k: stats.append(m))
    wait_for(lambda: len(states) > 5, 30, "the first robot states")
    start = states[-1]
    assert start.status is RobotStatus.NOT_ENGAGED and not start.engaged
    assert len(start.joint_positions_rad) == 7

    goal = np.array(start.ee_position_m) + np.array([0.03, 0.03, -0.02])  # 4.7 cm away
    publisher = bus.publisher(keys.robot_target)
    seq = 0

    def send_for(seconds, engaged=True):
        nonlocal seq
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            publisher.put(
                RobotTarget(
                    session=SESSION,
                    seq=seq,
                    source_ts_ns=time.time_ns(),
                    position_m=tuple(goal),
                    quaternion=start.ee_quaternion,
                    gripper_closed=False,
                    engaged=engaged,
                )
            )
            seq += 1
            time.sleep(0.005)  # 200 Hz is plenty for a fixed goal

    send_for(0.1, engaged=False)  # the start-up guard waits for a rising edge of `engaged`
    send_for(1.5)
    zsession.put(keys.robot_target, b'{"not": "a target"')  # garbage on the target key
    zsession.put(keys.robot_target, b"\xff\x00")
    send_for(1.0)
    with lock:
        last = states[-1]
    assert np.linalg.norm(np.array(last.ee_position_m) - goal) < 0.005
    assert last.engaged and last.status is RobotStatus.OK
    assert last.measured_ts_ns > start.measured_ts_ns and last.source_ts_ns > start.measured_ts_ns
    assert last.source_ts_ns <= last.source_applied_ts_ns <= last.measured_ts_ns
    assert robot_process.poll() is None, "the node died"

    # no new targets: the watchdog stops it, and it keeps publishing
    wait_for(lambda: states[-1].status is RobotStatus.STALE_TARGET, 5, "STALE_TARGET")
    wait_for(
        lambda: any(s.counters.get(f"dropped:{keys.robot_target}", 0) >= 2 for s in stats),
        5,
        "the dropped-garbage counter",
    )
    assert any(s.timings_us.get("ik", {}).get("p99", 0) > 0 for s in stats)

    commands = bus.publisher(keys.command)
    commands.put(
        Command(session=SESSION, seq=0, source_ts_ns=time.time_ns(), kind=CommandKind.ESTOP)
    )
    wait_for(lambda: states[-1].status is RobotStatus.ESTOP, 5, "ESTOP")
    commands.put(
        Command(session=SESSION, seq=1, source_ts_ns=time.time_ns(), kind=CommandKind.RESET)
    )
    wait_for(lambda: states[-1].status is RobotStatus.NOT_ENGAGED, 5, "NOT_ENGAGED after RESET")
    assert stats[-1].loops["robot"].ticks > 0

    robot_process.send_signal(signal.SIGTERM)
    robot_process.wait(timeout=10)
    out = robot_process.log_path.read_text()
    assert robot_process.returncode == 0, out
    for line in ("start pose", "status STALE_TARGET", "command estop", "status ESTOP", "stopped"):
        assert line in out, out
