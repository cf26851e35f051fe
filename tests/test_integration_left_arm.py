"""The left-armed virtual operator through the real services (``teleop up --arm left``)."""

import time

import numpy as np
import pytest

from teleop.status import attach_board, fault_counters
from teleop.up import StackOptions, run_stack
from tests.test_integration_stack import write_line_path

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
    run = run_stack(opts, probe=attach_board)
    result = run.result
    final_human, final_robot = result.human_m[-1], result.robot_m[-1]
    assert final_human[1] == pytest.approx(0.10, abs=1e-3), "the operator did not move 10 cm left"
    assert np.linalg.norm(final_robot - final_human) < 0.005, (final_human, final_robot)
    assert run.stack.restarts == {}
    assert fault_counters(run.probes[opts.session].report(time.time_ns())) == {}
    assert "bands on the left arm" in (tmp_path / "logs" / "kinematics.log").read_text()
