"""The fault bench's most important scenarios at small scale, on the real processes of one stack.

20 % loss on the sensor and increment paths during two moves; bad input on every key during a
hold (each payload counted and dropped, the robot still); then kill -9 of sync and of
kinematics in the middle of a move: seen through liveliness, robot holding, restarted by the
stack, tracking again without offset after the operator re-engages.
"""

import json

import pytest

from teleop.faults import bad_input, impairment, kill
from teleop.faults.harness import FaultHarness

pytestmark = pytest.mark.integration


def test_loss_then_bad_input_then_kill_of_sync_and_kinematics_mid_motion(tmp_path):
    with FaultHarness(tmp_path / "logs", session="faults_it") as h:
        lossy = impairment.run(h, ["loss_20pct"])["loss_20pct"]
        assert lossy["link"]["impair_lost"] > 50, lossy  # the impairment did reach the processes
        assert lossy["offset_at_rest_mm"] <= 1.0, lossy
        assert lossy["paper_filter_offset_mm"] > 5.0, lossy  # pure increments keep what was lost
        assert lossy["max_tcp_speed_m_s"] <= 1.1 * lossy["speed_limit_m_s"], lossy

        garbage = bad_input.run(h)
        # every payload counted and logged, nobody died, the robot still (the whole verdict shown)
        assert garbage["pass"], json.dumps(garbage, indent=1)

        for service in ("sync", "kinematics"):
            result = kill.kill(h, service)
            assert result["detected_ms"] is not None and result["detected_ms"] <= 200, (
                service,
                result,
            )
            assert result["restarted"], (service, result)
            assert result["hold_drift_mm"] <= 1.0, (service, result)
            assert result["max_tcp_speed_m_s"] <= 1.1 * result["speed_limit_m_s"], (service, result)
            assert result["offset_after_reengage_mm"] <= 1.0, (service, result)
        assert h.stack.restarts == {"sync": 1, "kinematics": 1}
