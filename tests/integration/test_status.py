"""`teleop status` as a command against a real router and service."""

import json
import subprocess
import sys
from pathlib import Path

from schemas.keys import SessionKeys
from teleop.status import STATS_STALE_S
from tests.waiting import wait_for

TELEOP = str(Path(sys.executable).with_name("teleop"))


def run_status(endpoint: str, session: str, seconds: float = 2.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            TELEOP,
            "status",
            "-m",
            "client",
            "-e",
            endpoint,
            "--no-multicast-scouting",
            "--session",
            session,
            "--once",
            str(seconds),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_status_of_a_real_service_shows_its_dropped_garbage_and_then_its_absence(
    router_endpoint, zsession
):
    keys = SessionKeys("st")
    flags = [
        "-m",
        "client",
        "-e",
        router_endpoint,
        "--no-multicast-scouting",
        "--session",
        keys.session,
    ]
    emg = subprocess.Popen(
        [TELEOP, "service", "emg", *flags], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        wait_for(
            lambda: list(zsession.liveliness().get(keys.alive("emg"))),
            120,
            "the emg service's token",
        )
        for payload in (b"{not json", b'{"session": "st"}', b"\x00" * 10):
            zsession.put(keys.emg_raw, payload)
        result = run_status(router_endpoint, keys.session, seconds=2.5)
        assert result.returncode == 0, result.stderr
        report = json.loads(result.stdout)
        emg_report = report["services"]["emg"]
        assert emg_report["alive"] is True and emg_report["stats_age_s"] < STATS_STALE_S
        assert emg_report["fault_counters"] == {f"dropped:{keys.emg_raw}": 3}
        assert f"emg: dropped:{keys.emg_raw} = 3" in report["problems"]
        expected = subprocess.run(
            [TELEOP, "status", *flags, "--once", "1.5", "--expect", "emg", "--expect", "robot"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert (
            expected.returncode == 1
            and "not alive and reporting within 1.5 s: robot" in expected.stderr
        )
    finally:
        emg.terminate()
        emg.wait(timeout=20)
    result = run_status(router_endpoint, keys.session, seconds=1.0)
    assert result.returncode == 1
    assert "no service of session 'st' answered within 1 s" in result.stderr


def test_json_or_expect_without_once_is_refused():
    for flags in (["--json"], ["--expect", "emg"]):
        result = subprocess.run(
            [TELEOP, "status", *flags], capture_output=True, text=True, timeout=60
        )
        assert result.returncode == 2 and f"{flags[0]} needs --once" in result.stderr
