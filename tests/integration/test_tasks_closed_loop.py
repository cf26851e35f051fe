"""The tasks bench's closed loop (teleop/bench/task_chain.py): the simulated person reaches the free
motion task's waypoints through the real kinematics, synchroniser and MuJoCo robot."""

from teleop.bench.task_chain import run_closed_loop


def test_the_closed_loop_operator_reaches_every_waypoint_with_the_armbands():
    result = run_closed_loop("free_motion", "armband", seed=1000, time_limit_s=20.0)
    assert result.success, result.detail
    assert result.failure is None
    assert 0.0 < result.completion_time_s < 20.0
    assert result.submovements >= 3  # at least one reach per waypoint
