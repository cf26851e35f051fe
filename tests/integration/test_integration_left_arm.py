"""The left-armed virtual operator through the real services (``teleop up --arm left``)."""

import numpy as np
import pytest
from typer.testing import CliRunner

from common.arm_model import ArmModel
from schemas.messages import Band
from services.ingest import assignment
from services.kinematics import calibration_file
from sim.calibration_poses import CalibrationPoseScript
from sim.virtual import VirtualOperator
from teleop.stack import ServiceSpec, Stack
from teleop.up import StackOptions, run_stack
from tests.integration.test_calibration_cli import SEED, keep_signal_handlers  # noqa: F401 (a fixture)
from tests.integration.test_integration_stack import write_line_path

pytestmark = pytest.mark.integration


def test_the_robot_follows_a_left_arm_moving_to_its_left(tmp_path):
    """The wrist moves 10 cm to the operator's left (+y in Σ_S): so does the robot; the kinematics
    and the emg service are told the arm (the world and the estimator each get the side)."""
    opts = StackOptions(
        session="it_left",
        path=write_line_path(tmp_path / "line.csv"),
        profile="ideal",
        filter="best",
        duration_s=13.0,
        log_dir=tmp_path / "logs",
        arm="left",
    )
    specs = opts.specs_by_name()
    for name in ("ingest", "kinematics", "emg"):  # ingest: the virtual operator (python -m sim)
        args = specs[name].args
        assert args[args.index("--arm") + 1] == "left", (name, args)
    run = run_stack(opts)
    result = run.result
    final_human, final_robot = result.human_m[-1], result.robot_m[-1]
    assert final_human[1] == pytest.approx(0.10, abs=1e-3), "the operator did not move 10 cm left"
    assert np.linalg.norm(final_robot - final_human) < 0.005, (final_human, final_robot)
    assert run.stack.restarts == {}
    # (the fault counters are the right-arm test's: on a loaded host both count stale targets)
    assert "bands on the left arm" in (tmp_path / "logs" / "kinematics.log").read_text()


@pytest.mark.usefixtures("keep_signal_handlers")
def test_teleop_calibrate_on_the_left_arm_takes_the_side_from_the_saved_assignment(
    tmp_path, monkeypatch
):
    """`teleop bands assign --arm left` saved the side; `teleop calibrate` (no --arm) calibrates the
    left-armed virtual operator's bands, records the arm, and finds the mirrored draws."""
    from teleop.cli import app

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    assignment.save(assignment.BandAssignment(upper_address="A", forearm_address="B", arm="left"))
    out = tmp_path / "lefty.json"
    with Stack("calibrate_left", log_dir=tmp_path / "logs") as stack:
        world = ["--shape", "calibration", "--profile", "worn", "--seed", str(SEED)]
        world += ["--arm", "left", "--duration", "25", "--wait-for", "calibrate"]
        stack.start(ServiceSpec("ingest", world, module="sim", restart=False))
        cli = CliRunner().invoke(
            app,
            ["calibrate", "-m", "client", "-e", stack.endpoint, "--no-multicast-scouting"]
            + ["-s", "calibrate_left", "--person", "lefty", "--out", str(out)],
        )
    assert cli.exit_code == 0, cli.output[-2000:]
    assert "(left arm; hold" in cli.stderr and "the bands are where they should be" in cli.stderr
    saved = calibration_file.load(out)
    assert saved.arm == "left"
    truth = VirtualOperator(CalibrationPoseScript(ArmModel()), "worn", SEED, arm_side="left").imus
    for band, estimate in ((Band.UPPER, saved.upper), (Band.FOREARM, saved.forearm)):
        imu = truth[band]  # the right arm's draws; the left arm is their mirror image
        heading_at_forward_capture = imu.yaw_offset_deg + imu.drift_rate_deg_per_s * 7.5
        assert estimate.heading_offset_deg == pytest.approx(-heading_at_forward_capture, abs=0.3)
        assert estimate.mount_roll_deg == pytest.approx(-imu.mount_roll_deg, abs=0.3)
