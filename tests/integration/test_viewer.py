"""The viewer as a process: bus messages in, a real rerun recording (.rrd) out."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import zenoh

from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import (
    EmgFrame,
    GripState,
    OperatorTruth,
    RobotState,
    RobotStatus,
    ServiceStats,
)

KEYS = SessionKeys("view")
RERUN = Path(sys.executable).with_name("rerun")


def _wait_alive(session: zenoh.Session, key: str, timeout=60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if list(session.liveliness().get(key)):
            return
        time.sleep(0.2)
    raise TimeoutError(key)


def test_viewer_writes_trails_emg_and_grip_to_an_rrd(router_endpoint, zsession, tmp_path):
    rrd = tmp_path / "view.rrd"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.viewer",
            "-m",
            "client",
            "-e",
            router_endpoint,
            "--no-multicast-scouting",
            "--session",
            KEYS.session,
            "--rerun",
            f"save:{rrd}",
        ]
    )
    try:
        _wait_alive(zsession, KEYS.alive("viewer"))
        bus = Bus(zsession, "test")
        truth, state = bus.publisher(KEYS.operator_truth), bus.publisher(KEYS.robot_state)
        emg, grip = bus.publisher(KEYS.emg_raw), bus.publisher(KEYS.grip)
        emg_stats = bus.publisher(KEYS.stats("emg"))
        for i in range(60):
            now = time.time_ns()
            y = 0.002 * i
            truth.put(
                OperatorTruth(
                    session="view",
                    seq=i,
                    source_ts_ns=now,
                    wrist_position_m=(0.4, y, 0.0),
                    forearm_quaternion=(1, 0, 0, 0),
                    grip_intent=i > 30,
                )
            )
            state.put(
                RobotState(
                    session="view",
                    seq=i,
                    source_ts_ns=now,
                    measured_ts_ns=now,
                    joint_positions_rad=[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
                    ee_position_m=(0.3, y, 0.5),
                    ee_quaternion=(0, 1, 0, 0),
                    gripper_width_m=0.08,
                    status=RobotStatus.STALE_TARGET if 20 <= i < 25 else RobotStatus.OK,
                    engaged=i > 5,
                )
            )
            if i in (10, 40):  # the emg service counted 3 garbage frames, then 2 more
                emg_stats.put(
                    ServiceStats(
                        session="view",
                        seq=i,
                        source_ts_ns=now,
                        service="emg",
                        counters={f"dropped:{KEYS.emg_raw}": 3 if i == 10 else 5, "frames": i},
                        counter_kinds={f"dropped:{KEYS.emg_raw}": "fault"},
                    )
                )
            emg.put(
                EmgFrame(
                    session="view",
                    seq=i,
                    source_ts_ns=now,
                    samples=[[i % 100] * 8, [-(i % 100)] * 8],
                )
            )
            grip.put(
                GripState(
                    session="view",
                    seq=i,
                    source_ts_ns=now,
                    probability=0.9 if i > 30 else 0.1,
                    closed=i > 30,
                )
            )
            time.sleep(0.01)
        time.sleep(0.5)
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) == 0
    assert rrd.stat().st_size > 0
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    printed = subprocess.run(
        [str(RERUN), "rrd", "print", str(rrd)], capture_output=True, text=True
    ).stdout
    for entity in (
        "/world/robot/tcp_trail",
        "/world/operator/wrist_trail",
        "/world/robot/joint_transforms/panda_joint4",
        "/world/panda/collision_geometries/mesh/panda_link4/collision_0",
        "/emg/ch8",
        "/grip/probability",
    ):
        assert entity in printed, entity
    table = subprocess.run(
        [str(RERUN), "rrd", "print", "-vvv", str(rrd)], capture_output=True, text=True
    ).stdout
    health = [line for line in table.splitlines() if "[emg: " in line or "[robot: " in line]
    assert [h.split("┆")[-1].strip(" │[]") for h in health] == [
        "emg: dropped:emg/raw +3 (total 3)",
        "robot: STALE_TARGET",
        "robot: STALE_TARGET over, now OK",
        "emg: dropped:emg/raw +2 (total 5)",
    ], health
