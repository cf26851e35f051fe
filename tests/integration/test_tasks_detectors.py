"""Task success detectors on scripted successes and failures, directly in MuJoCo (no processes).

Each trial runs the real robot core (governor, IK, PD, MuJoCo) with the task's scene, driven by
the scripted operator's true pose (``teleop.bench.tasks.run_direct``); a failure is scripted by
planning on a doctored copy of the layout, so the operator acts on a wrong belief. No trial may
take an arm joint beyond its limits.
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial

import mujoco
import numpy as np
import pytest

from common.task_layout import CUBE, TABLE_TOP_Z_M, TIME_LIMIT_S, Box, layout
from schemas.messages import TaskOutcome
from services.robot.core import RobotCore
from services.robot.scenes import BUILDERS
from services.robot.tasks.detectors import make_monitor
from sim.task_operator import home_tcp_m, plan_task
from teleop.bench.tasks import run_direct


def _plan(task_layout, seed=0):
    return plan_task(task_layout, home_tcp_m(), np.random.default_rng(seed))


def _assert_joints_within_limits(result):
    assert result.joint_limit_margin_rad > 0, result


@pytest.mark.parametrize("task", ["free_motion", "handover", "pick_and_place"])
def test_the_scripted_armband_operator_succeeds(task):
    result = run_direct(task, "armband", seed=3)
    assert result.success, result.detail
    assert 3.0 < result.completion_time_s < TIME_LIMIT_S
    _assert_joints_within_limits(result)


def test_touching_a_wall_fails_free_motion_at_once():
    seed = 1
    wrong = replace(layout("free_motion", seed), obstacles=())  # the operator does not see the wall
    result = run_direct("free_motion", "haptic", seed, plan=_plan(wrong))
    assert not result.success
    assert "touched obstacle_0" in result.detail
    assert result.completion_time_s < 6.0  # on the way to the second waypoint, not a time-out
    _assert_joints_within_limits(result)


def test_a_waypoint_passed_5_cm_above_is_not_reached_and_free_motion_times_out():
    seed = 5
    real = layout("free_motion", seed)
    believed = real.waypoints_m.copy()
    believed[1] += [0.0, 0.0, 0.05]  # the operator aims 5 cm above the second waypoint
    plan = _plan(replace(real, waypoints_m=believed))
    result = run_direct(
        "free_motion", "armband", seed, plan=plan, time_limit_s=plan.duration_s + 1.0
    )
    assert not result.success
    assert (
        result.detail.startswith("time-out") and "(1/3 waypoints)" in result.detail
    )  # in order: not 2/3
    _assert_joints_within_limits(result)


def test_a_cube_let_go_beyond_the_table_edge_fails_the_handover_when_it_falls():
    seed = 5
    real = layout("handover", seed)
    beyond_edge = np.array([0.30, -0.545, real.palm.center_m[2]])  # the table ends at y = -0.50 m
    wrong = replace(
        real,
        palm=Box(beyond_edge, real.palm.half_size_m),
        zone=Box(beyond_edge + [0.0, 0.0, 0.055], real.zone.half_size_m),
    )
    plan = _plan(wrong, seed)
    result = run_direct("handover", "haptic", seed, plan=plan, time_limit_s=plan.duration_s + 1.5)
    assert not result.success
    assert result.detail == "the cube fell off the table"
    assert result.completion_time_s < plan.duration_s  # when it fell, not a time-out
    _assert_joints_within_limits(result)


def test_a_cube_put_down_beside_the_receiver_is_a_handover_time_out():
    seed = 2
    real = layout("handover", seed)
    on_table = np.array([real.cube.position_m[0] + 0.02, -0.15, TABLE_TOP_Z_M + 0.005])
    wrong = replace(
        real, palm=Box(on_table, real.palm.half_size_m), zone=Box(on_table, real.zone.half_size_m)
    )
    plan = _plan(wrong)
    limit = (
        plan.duration_s + 1.5
    )  # the operator is done by then: a shorter time-out, a shorter test
    result = run_direct("handover", "haptic", seed, plan=plan, time_limit_s=limit)
    assert not result.success
    assert result.detail.startswith("time-out") and "cube lifted" in result.detail
    assert result.completion_time_s == pytest.approx(limit, abs=0.05)
    _assert_joints_within_limits(result)


def test_a_cube_placed_4_cm_off_the_mark_fails_pick_and_place():
    seed = 4
    real = layout("pick_and_place", seed)
    wrong = replace(real, target_m=real.target_m + [0.04, 0.0, 0.0])
    plan = _plan(wrong)
    result = run_direct(
        "pick_and_place", "haptic", seed, plan=plan, time_limit_s=plan.duration_s + 1.5
    )
    assert not result.success
    assert result.detail.startswith("time-out") and "cube lifted" in result.detail
    _assert_joints_within_limits(result)


def _settle_cube(task_layout, position, quaternion, lifted=True):
    """A pick-and-place monitor watching the cube put at (position, quaternion) for 1 s."""
    core = RobotCore(scene=partial(BUILDERS["pick_and_place"], layout=task_layout))
    model, data = core.sim.model, core.sim.data
    qpos = model.jnt_qposadr[model.joint(CUBE).id]
    data.qpos[qpos : qpos + 7] = [*position, *quaternion]
    mujoco.mj_forward(model, data)
    monitor = make_monitor(model, task_layout)
    monitor.lifted = lifted  # as if the operator had carried it there
    progress = None
    for i in range(1000):
        core.tick(i * 1e-3)
        monitor.step(data)
        if i % 10 == 0:
            progress = monitor.update(data, engaged=True)
    return progress


def test_pick_and_place_needs_the_cube_upright_on_the_mark():
    task_layout = layout("pick_and_place", 0)
    rest = [*task_layout.target_m[:2], TABLE_TOP_Z_M + 0.025]
    upright = _settle_cube(task_layout, rest, [1.0, 0.0, 0.0, 0.0])
    assert upright.outcome is TaskOutcome.SUCCESS, upright.detail
    on_its_side = _settle_cube(task_layout, rest, [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])
    assert on_its_side.outcome is TaskOutcome.RUNNING
    never_lifted = _settle_cube(task_layout, rest, [1.0, 0.0, 0.0, 0.0], lifted=False)
    assert never_lifted.outcome is TaskOutcome.RUNNING  # it must have been carried there
