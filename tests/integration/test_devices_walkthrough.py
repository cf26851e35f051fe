"""docs/devices.md's first-day walkthrough (scan, assign, calibrate, up), run as written against the
simulated bands: real processes, a real router, the real driver over the local radio."""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from common.net import free_tcp_port, wait_for_tcp
from tests.unit.test_devices_walkthrough import REPO, walkthrough_lines


@pytest.mark.integration
def test_first_day_walkthrough_against_the_simulated_bands(tmp_path):
    router, radio = free_tcp_port(), free_tcp_port()
    env = {
        **os.environ,
        "HOME": str(tmp_path),
        "XDG_CONFIG_HOME": str(tmp_path / ".config"),
        "PYTHONUNBUFFERED": "1",
    }
    jobs: list[subprocess.Popen] = []
    logs = tmp_path / "logs"
    logs.mkdir()

    def argv(line: str) -> list[str]:
        line = (
            line.replace("7447", str(router))
            .replace("7450", str(radio))
            .replace("~", str(tmp_path))
        )
        words = shlex.split(line)
        if words[0] == "teleop":
            words = [str(Path(sys.executable).parent / "teleop")] + words[1:]
        elif words[0] == "python":
            words[0] = sys.executable
        if words[1:3] == ["up", "--device"]:
            words += ["--duration", "16", "--port", "0", "--log-dir", str(logs)]
        return words

    try:
        for line in walkthrough_lines():
            if line.startswith("kill"):
                for job in re.findall(r"%(\d+)", line):
                    proc = jobs[int(job) - 1]
                    proc.send_signal(signal.SIGTERM)
                    proc.wait(15)
                continue
            if line.endswith("&"):
                out = open(logs / f"job{len(jobs) + 1}.log", "wb")
                jobs.append(
                    subprocess.Popen(
                        argv(line[:-1]),
                        env=env,
                        cwd=REPO,
                        stdout=out,
                        stderr=subprocess.STDOUT,
                        start_new_session=True,
                    )
                )
                if "router" in line:
                    wait_for_tcp("127.0.0.1", router, timeout_s=300)
                if "--bands-listen" in line:
                    wait_for_tcp("127.0.0.1", radio, timeout_s=300)  # a loaded host imports slowly
                continue
            done = subprocess.run(
                argv(line), env=env, cwd=REPO, capture_output=True, text=True, timeout=400
            )
            assert done.returncode == 0, f"{line}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
            if "bands scan" in line:
                assert done.stdout.count("1.5.1970") == 2
            if "bands assign" in line:
                saved = json.loads(
                    (tmp_path / ".config" / "armband-teleop" / "bands.json").read_text()
                )
                assert (saved["upper_address"], saved["forearm_address"]) == (
                    "E0:6A:11:00:00:01",
                    "E0:6A:11:00:00:02",
                )
            if "teleop calibrate" in line:
                assert (
                    tmp_path / ".config" / "armband-teleop" / "calibration" / "me.json"
                ).is_file()
            if "teleop up" in line:
                assert "Tracking: operator wrist vs robot TCP" in done.stdout
                ingest = (logs / "ingest.log").read_text()
                assert (
                    "forearm band E0:6A:11:00:00:02: connected, streaming IMU and raw EMG" in ingest
                )
        # the calibration's ingest, stopped while the bands were connected,
        # left them in normal sleep
        assert (logs / "job4.log").read_text().count("back to normal sleep") == 2
    finally:
        for proc in jobs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()


@pytest.mark.integration
def test_calibrate_reports_bands_worn_swapped(tmp_path):
    """The band assigned to the upper arm sits on the forearm:
    the elbow bend at calibration says so."""
    from teleop.stack import ServiceSpec, Stack

    radio = f"tcp/127.0.0.1:{free_tcp_port()}"
    with Stack("swapped", log_dir=tmp_path / "logs") as stack:
        stack.start(
            ServiceSpec(
                "sim",
                [
                    "--bands-listen",
                    radio,
                    "--shape",
                    "calibration",
                    "--swapped",
                    "--duration",
                    "40",
                    "--wait-for",
                    "calibrate",
                ],
                module="sim",
                restart=False,
            )
        )
        stack.start(
            ServiceSpec(
                "ingest",
                [
                    "--source",
                    "myo",
                    "--radio",
                    radio,
                    "--upper-address",
                    "E0:6A:11:00:00:01",
                    "--forearm-address",
                    "E0:6A:11:00:00:02",
                ],
            )
        )
        teleop = str(Path(sys.executable).parent / "teleop")
        done = subprocess.run(
            [
                teleop,
                "calibrate",
                "-m",
                "client",
                "-e",
                stack.endpoint,
                "--no-multicast-scouting",
                "-s",
                "swapped",
                "--person",
                "x",
                "--out",
                str(tmp_path / "x.json"),
                "--timeout",
                "200",
            ],
            capture_output=True,
            text=True,
            timeout=400,
        )
    assert done.returncode == 1, done.stderr[-2000:]
    assert "the bands look swapped" in done.stderr and not (tmp_path / "x.json").exists()
