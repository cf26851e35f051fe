"""teleop.bench.robot_tick: every part of the tick is timed on every tick (the bench runs)."""

import pytest

from teleop.bench.robot_tick import measure


@pytest.mark.parametrize("paced", [False, True])
def test_the_tick_bench_times_every_part_of_every_tick(paced):
    parts, cpu_us = measure(seconds=0.05, paced=paced)
    assert set(parts) == {"convert target", "tick", "governor", "ik", "controller", "mj_step"}
    assert all(len(us) == 50 for us in parts.values())  # one per tick: the IK ran on each
    assert all((us > 0).all() for us in parts.values()) and cpu_us > 0


def test_a_warm_twin_ticks_beside_the_measured_core_without_changing_what_is_timed():
    parts, cpu_us = measure(seconds=0.05, paced=False, warm_twin=True)
    assert all(len(us) == 50 for us in parts.values())  # the twin's ticks are not counted
    assert cpu_us > 0
