"""Two hosts, as in the paper: the operator's side and the robot's side in two network namespaces.

Host 1 (namespace A, 10.77.0.1) runs the router, ingest, emg and kinematics; host 2 (namespace
B, 10.77.0.2) runs sync, robot and a recorder; a veth pair joins them, so every increment and
every robot state crosses it. Only the namespaces and the veth pair this test creates are touched
(never the host's interfaces), and they are deleted in any case.

Needs root and iproute2 (``ip netns``); elsewhere it is skipped, not passed.
Select or deselect it with ``-m netns``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from schemas.messages import OperatorTruth, RobotState
from teleop.faults.operator import FaultPath
from teleop.recording.read import read_recording
from teleop.tracking import align
from teleop.up import DEMO_EMG_CALIBRATION

pytestmark = [pytest.mark.integration, pytest.mark.netns]

REPO = Path(__file__).resolve().parents[2]
HOST_1, HOST_2 = "10.77.0.1", "10.77.0.2"
PORT = 7447
SESSION = "twohosts"
#: Path: one 8 cm move along +y, one along +z, then the operator holds (FaultPath's square).
PATH = FaultPath(side_m=0.08, move_s=1.2, hold_s=1.8, lead_s=1.0)
PATH_S = 6.0
OPERATOR_S = 6.5 + PATH_S + 2.5  # the script's preamble (sim.script) + path + hold


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    """Namespaces A and B joined by a veth pair; yields their names."""
    if os.geteuid() != 0:
        pytest.skip("needs root to create network namespaces")
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2 (`ip`); e.g. apt-get install iproute2")
    a, b = f"tfz{os.getpid()}a", f"tfz{os.getpid()}b"
    created = []
    try:
        for ns in (a, b):
            try:
                _ip("netns", "add", ns)
            except subprocess.CalledProcessError as exc:
                pytest.skip(f"`ip netns add` does not work here: {exc.stderr.strip()}")
            created.append(ns)
        # Both ends are created inside the namespaces: the host's own namespace never sees them.
        _ip("-n", a, "link", "add", "veth1", "type", "veth", "peer", "name", "veth2", "netns", b)
        for ns, dev, addr in ((a, "veth1", HOST_1), (b, "veth2", HOST_2)):
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield a, b
    finally:
        for ns in created:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def _start(ns: str, args: list[str], log: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("TELEOP_IMPAIR", None)
    return subprocess.Popen(
        ["ip", "netns", "exec", ns, sys.executable, *args],
        cwd=REPO,
        env=env,
        stdout=open(log, "wb"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


def _service(name: str, *options: str) -> list[str]:
    module = (
        "sim" if name == "ingest" else f"services.{name}"
    )  # the virtual operator, in the ingest's place
    return [
        "-m",
        module,
        "-m",
        "client",
        "-e",
        f"tcp/{HOST_1}:{PORT}",
        "--no-multicast-scouting",
        "--session",
        SESSION,
        *options,
    ]


def test_the_demo_runs_across_two_hosts_joined_by_a_veth_pair(two_hosts, tmp_path):
    a, b = two_hosts
    path_csv = PATH.write_csv(tmp_path / "path.csv", PATH_S)
    recording = tmp_path / "run.mcap"
    procs: dict[str, subprocess.Popen] = {}
    try:
        procs["router"] = _start(
            a,
            ["-m", "teleop.router", "-l", f"tcp/{HOST_1}:{PORT}", "--no-multicast-scouting"],
            tmp_path / "router.log",
        )
        # Host 2 reaches the router on host 1 over the veth pair before anything depends on it.
        subprocess.run(
            [
                "ip",
                "netns",
                "exec",
                b,
                sys.executable,
                "-c",
                f"from common.net import wait_for_tcp; wait_for_tcp('{HOST_1}', {PORT}, 30.0)",
            ],
            cwd=REPO,
            check=True,
            capture_output=True,
        )
        procs["robot"] = _start(b, _service("robot"), tmp_path / "robot.log")
        procs["sync"] = _start(b, _service("sync", "--filter", "best"), tmp_path / "sync.log")
        procs["recorder"] = _start(
            b,
            [
                "-c",
                "from teleop.cli import app; app()",
                "record",
                str(recording),
                "--session",
                SESSION,
                "-m",
                "client",
                "-e",
                f"tcp/{HOST_1}:{PORT}",
                "--no-multicast-scouting",
            ],
            tmp_path / "recorder.log",
        )
        procs["kinematics"] = _start(a, _service("kinematics"), tmp_path / "kinematics.log")
        procs["emg"] = _start(
            a, _service("emg", "--calibrate-stream", DEMO_EMG_CALIBRATION), tmp_path / "emg.log"
        )
        # The operator starts its script once the whole pipeline, on both hosts, is alive.
        procs["ingest"] = _start(
            a,
            _service(
                "ingest",
                "--path",
                str(path_csv),
                "--profile",
                "ideal",
                "--duration",
                f"{OPERATOR_S:g}",
                "--wait-for",
                "robot,sync,kinematics,emg",
            ),
            tmp_path / "ingest.log",
        )
        deadline = time.monotonic() + 240 + OPERATOR_S
        while procs["ingest"].poll() is None:
            for name, proc in procs.items():
                assert proc.poll() is None or name == "ingest", (
                    f"{name} exited ({proc.returncode}): "
                    f"{(tmp_path / f'{name}.log').read_text()[-2000:]}"
                )
            assert time.monotonic() < deadline, "the operator did not finish in time"
            time.sleep(0.5)
        assert procs["ingest"].returncode == 0, (tmp_path / "ingest.log").read_text()[-2000:]
        time.sleep(0.5)  # the last robot states reach the recorder
    finally:
        # The recorder first, and to its end: it writes the file's summary as it closes, and closing
        # its zenoh subscriptions while the router goes down could outlast the wait (a killed
        # recorder leaves a file without its summary).
        for group in (("recorder",), ("ingest", "emg", "kinematics", "sync", "robot", "router")):
            running = [
                procs[name] for name in group if name in procs and procs[name].poll() is None
            ]
            for proc in running:
                os.killpg(proc.pid, signal.SIGTERM)
            for proc in running:
                try:
                    proc.wait(timeout=30 if group == ("recorder",) else 10)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()

    truth, states = [], []
    for msg in read_recording(recording, include=["truth/operator", "robot/state"]):
        if msg.key.endswith("truth/operator"):
            truth.append(OperatorTruth.model_validate_json(msg.data))
        else:
            states.append(RobotState.model_validate_json(msg.data))
    assert truth and states, (
        f"the recorder on host 2 saw {len(truth)} truth and {len(states)} robot samples"
    )
    result = align(
        np.array([m.source_ts_ns for m in truth]),
        np.array([m.wrist_position_m for m in truth]),
        np.array([m.measured_ts_ns for m in states]),
        np.array([m.ee_position_m for m in states]),
        np.array([m.engaged for m in states]),
    )
    final_human, final_robot = result.human_m[-1], result.robot_m[-1]
    assert np.linalg.norm(final_human) > 0.08, (
        f"the operator moved only {final_human} m since the engage"
    )
    assert np.linalg.norm(final_robot - final_human) < 0.002, (final_human, final_robot)
    rmse = np.sqrt(np.mean(np.sum(result.error_m**2, axis=1)))
    assert rmse < 0.02, f"tracking RMSE {rmse * 1e3:.1f} mm across the two hosts"
