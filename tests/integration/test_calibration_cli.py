"""`teleop calibrate` on the live bus with the virtual operator doing the poses."""

from __future__ import annotations

import json
import signal

import pytest
from typer.testing import CliRunner

from common.arm_model import ArmModel
from schemas.messages import Band
from services.kinematics import calibration_file
from sim.calibration_poses import CalibrationPoseScript
from sim.virtual import VirtualOperator
from teleop.stack import ServiceSpec, Stack

SEED = 7


@pytest.fixture
def keep_signal_handlers():
    """`teleop calibrate`, like every service, handles SIGINT/SIGTERM; give them back to pytest."""
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in handlers.items():
        signal.signal(sig, handler)


@pytest.mark.integration
def test_calibrate_on_the_bus_recovers_the_virtual_operators_bands(tmp_path, keep_signal_handlers):
    from teleop.cli import app

    out = tmp_path / "cal" / "tester.json"
    with Stack("calibrate_it", log_dir=tmp_path / "logs") as stack:
        stack.start(
            ServiceSpec(
                "ingest",
                [
                    "--shape",
                    "calibration",
                    "--profile",
                    "worn",
                    "--seed",
                    str(SEED),
                    "--duration",
                    "25",
                    "--wait-for",
                    "calibrate",
                ],
                module="sim",
                restart=False,
            )
        )
        cli = CliRunner().invoke(
            app,
            [
                "calibrate",
                "-m",
                "client",
                "-e",
                stack.endpoint,
                "--no-multicast-scouting",
                "-s",
                "calibrate_it",
                "--person",
                "tester",
                "--out",
                str(out),
                "--json",
            ],
        )
    assert cli.exit_code == 0, cli.output[-2000:]
    assert "captured the hang pose" in cli.stderr and "captured the forward pose" in cli.stderr
    saved = calibration_file.load(out)
    assert json.loads(cli.stdout)["person"] == "tester" == saved.person
    # The same simulated person, offline: its bands' true heading offsets and mount rolls.
    truth = VirtualOperator(CalibrationPoseScript(ArmModel()), "worn", SEED).imus
    for band, estimate in ((Band.UPPER, saved.upper), (Band.FOREARM, saved.forearm)):
        imu = truth[band]
        heading_at_forward_capture = imu.yaw_offset_deg + imu.drift_rate_deg_per_s * 7.5
        assert estimate.heading_offset_deg == pytest.approx(heading_at_forward_capture, abs=0.3)
        assert estimate.mount_roll_deg == pytest.approx(imu.mount_roll_deg, abs=0.3)


def test_calibrate_says_why_when_no_band_data_arrives(
    router_endpoint, tmp_path, keep_signal_handlers
):
    from teleop.cli import app

    result = CliRunner().invoke(
        app,
        [
            "calibrate",
            "-m",
            "client",
            "-e",
            router_endpoint,
            "--no-multicast-scouting",
            "-s",
            "nobody_here",
            "--person",
            "x",
            "--out",
            str(tmp_path / "x.json"),
            "--timeout",
            "1",
        ],
    )
    assert result.exit_code == 1
    assert "no hang pose within 1 s" in result.output and "no IMU data" in result.output
    assert not (tmp_path / "x.json").exists()
