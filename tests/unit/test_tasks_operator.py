"""The scripted operator's task plans and the virtual haptic device
(no simulation, no processes)."""

from __future__ import annotations

import numpy as np
import pytest

from common.arm_model import ArmModel
from common.task_layout import TASKS, Box, layout
from sim.haptic import HAPTIC_SCALE, HandTremor, HapticOperator, HapticParams
from sim.script import ENGAGE_TIMES_S, PATH_START_S
from sim.task_operator import (
    GRASP_ABOVE_CENTRE_M,
    REACTION_S,
    armband_script,
    home_tcp_m,
    make_plan,
    over_walls,
)

SEEDS = range(10)


@pytest.mark.parametrize("task", TASKS)
def test_plans_are_short_human_paced_and_reachable(task):
    for seed in SEEDS:
        plan = make_plan(task, seed)
        assert PATH_START_S + plan.duration_s <= 25.0  # a trial's script stays short
        assert all(s.start_s + s.duration_s <= plan.duration_s for s in plan.strokes)
        # between a stroke that stops and the next one, at least a reaction delay
        ends = [s.start_s + s.duration_s for s in plan.strokes]
        gaps = [b.start_s - a_end for a_end, b in zip(ends, plan.strokes[1:]) if b.start_s >= a_end]
        assert gaps and min(gaps) >= REACTION_S[0] - 1e-9
        for on, off in plan.grip_intervals:
            assert 0 < on < off < plan.duration_s
        armband_script(ArmModel(), plan)  # raises if the wrist would leave the arm's reach
        HapticOperator(plan, HAPTIC_SCALE, seed)  # raises if the stylus would leave its workspace


def test_plans_depend_on_the_seed_only():
    t = np.linspace(0.0, 12.0, 200)
    np.testing.assert_array_equal(
        make_plan("pick_and_place", 3).displacement(t),
        make_plan("pick_and_place", 3).displacement(t),
    )
    assert not np.allclose(
        make_plan("pick_and_place", 3).displacement(t),
        make_plan("pick_and_place", 4).displacement(t),
    )
    assert not np.allclose(
        layout("pick_and_place", 3).cube.position_m, layout("pick_and_place", 4).cube.position_m
    )


def test_the_pick_and_place_plan_squeezes_at_the_cube_and_lets_go_at_the_mark():
    task_layout = layout("pick_and_place", 5)
    plan = make_plan("pick_and_place", 5)
    ((on, off),) = plan.grip_intervals
    tcp = home_tcp_m() + plan.displacement([on, off])  # displacements are from the home TCP
    np.testing.assert_allclose(tcp[0, :2], task_layout.cube.position_m[:2], atol=1e-9)
    np.testing.assert_allclose(tcp[1, :2], task_layout.target_m[:2], atol=1e-9)
    assert tcp[0, 2] == pytest.approx(task_layout.cube.position_m[2] + GRASP_ABOVE_CENTRE_M)
    assert plan.yaw([on])[0] == pytest.approx(task_layout.cube.yaw_rad)


def test_a_move_across_a_wall_goes_over_it_and_one_beside_it_does_not():
    wall = Box(np.array([0.4, 0.0, 0.41]), np.array([0.06, 0.01, 0.07]))
    over = over_walls(np.array([0.36, 0.18, 0.42]), np.array([0.36, -0.18, 0.42]), [wall])
    assert len(over) == 2
    assert all(v[2] == pytest.approx(0.48 + 0.10) for v in over)
    assert over[0][1] > 0.0 > over[1][1]  # where the hand enters the wall's reach, then leaves it
    assert over_walls(np.array([0.36, 0.3, 0.42]), np.array([0.2, 0.3, 0.42]), [wall]) == []


class FakeClock:
    def __init__(self):
        self.ns = 1_000_000_000_000

    def __call__(self) -> int:
        return self.ns


def test_the_haptic_device_streams_the_plan_divided_by_the_scale():
    plan = make_plan("handover", 1)
    clock = FakeClock()
    device = HapticOperator(plan, HAPTIC_SCALE, seed=1, clock=clock)
    device.connect()
    t0 = clock.ns
    poses, grips, commands, truth = [], [], [], []
    while clock.ns - t0 < (PATH_START_S + plan.duration_s) * 1e9:
        clock.ns = max(clock.ns + 1, device.next_due_ns())
        r = device.read()
        poses += r.poses
        grips += r.grips
        commands += r.commands
        truth += r.truth
    stamps = np.array([p.source_ts_ns for p in poses])
    np.testing.assert_array_equal(np.diff(stamps), 20_000_000)  # 50 Hz
    assert [c.source_ts_ns - t0 for c in commands] == [int(t * 1e9) for t in ENGAGE_TIMES_S]
    t = (stamps - t0) / 1e9
    position = np.array([p.position_m for p in poses])
    resolution = HapticParams().resolution_m
    np.testing.assert_allclose(position / resolution, np.round(position / resolution), atol=1e-6)
    expected = plan.displacement(t - PATH_START_S) / HAPTIC_SCALE
    error = position - expected  # tremor and quantisation only
    assert np.sqrt(np.mean(error**2)) == pytest.approx(HapticParams().tremor_rms_m, rel=0.3)
    assert [g.closed for g in grips] == list(plan.grip(t - PATH_START_S))
    assert any(g.closed for g in grips) and len(truth) > len(poses)


def test_hand_tremor_has_the_rms_it_is_given():
    params = HapticParams(tremor_rms_m=1e-4)
    tremor = HandTremor(params, np.random.default_rng(0)).displacement(np.arange(0, 60, 0.001))
    np.testing.assert_allclose(np.sqrt(np.mean(tremor**2, axis=0)), 1e-4, rtol=0.15)


def test_a_plan_too_large_for_the_stylus_workspace_is_refused():
    with pytest.raises(ValueError, match="workspace"):
        HapticOperator(make_plan("handover", 0), scale=2.0)
