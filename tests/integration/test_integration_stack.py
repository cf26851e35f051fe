"""The whole stack as real processes over a real router (issue 2's end-to-end checks)."""

import time

import numpy as np
import pytest

from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import ServiceStats
from teleop.stack import Stack
from teleop.status import attach_board, fault_counters
from teleop.up import PIPELINE, StackOptions, run_stack
from tests.waiting import wait_for

pytestmark = pytest.mark.integration

#: How long the services' stats may take to show what they dropped [s] (1 Hz stats, a loaded host).
STATS_TIMEOUT_S = 15.0


def write_line_path(path, dy_m=0.10, move_s=2.0, hold_s=2.5):
    """A wrist path CSV: hold, a minimum-jerk 10 cm move along +y, hold."""
    t = np.arange(0.0, 0.5 + move_s + hold_s, 0.01)
    s = np.clip((t - 0.5) / move_s, 0.0, 1.0)
    y = dy_m * (10 * s**3 - 15 * s**4 + 6 * s**5)
    with open(path, "w") as f:
        f.write("t_s,x_m,y_m,z_m\n")
        for ti, yi in zip(t, y):
            f.write(f"{ti:.3f},0.0,{yi:.6f},0.0\n")
    return path


@pytest.mark.parametrize("filter_name", ["paper", "best"])
def test_robot_follows_a_10cm_wrist_displacement(tmp_path, filter_name):
    opts = StackOptions(
        session=f"it_{filter_name}",
        path=write_line_path(tmp_path / "line.csv"),
        profile="ideal",
        filter=filter_name,
        duration_s=13.0,
        log_dir=tmp_path / "logs",
    )
    run = run_stack(opts, probe=attach_board)
    result, stack = run.result, run.stack
    final_human, final_robot = result.human_m[-1], result.robot_m[-1]
    assert abs(final_human[1] - 0.10) < 1e-3, "the operator did not move 10 cm"
    assert np.linalg.norm(final_robot - final_human) < 0.005, (final_human, final_robot)
    assert stack.restarts == {}
    assert fault_counters(run.probes[opts.session].report(time.time_ns())) == {}, (
        "a clean run counts no faults"
    )


def test_malformed_messages_on_every_key_are_dropped_and_services_live_on(tmp_path):
    keys = SessionKeys("garbage")
    with Stack(keys.session, log_dir=tmp_path / "logs") as stack:
        for name in PIPELINE:
            stack.start(StackOptions().specs_by_name()[name])
        stack.wait_alive(list(PIPELINE))
        stats: dict[str, ServiceStats] = {}
        bus = Bus(stack.session, "test")
        bus.subscribe(keys.stats_all, ServiceStats, lambda m, k: stats.__setitem__(m.service, m))
        board = attach_board(bus, keys)
        targets = [
            keys.imu_upper,
            keys.imu_forearm,
            keys.emg_raw,
            keys.emg_model,
            keys.grip,
            keys.arm_increment,
            keys.robot_target,
            keys.robot_state,
            keys.command,
        ]
        payloads = [
            b"",
            b"\x00\xff" * 50,
            b"{}",
            b'{"schema_version": 99}',
            b"[1,2,3]",
            b'{"seq": NaN}',
        ]
        for key in targets:
            for p in payloads:
                stack.session.put(key, p)

        def dropped() -> dict[str, int]:
            return {
                name: sum(v for k, v in s.counters.items() if k.startswith("dropped:"))
                for name, s in dict(stats).items()
            }

        # Every service counts the garbage on the keys it subscribes to, as its next stats
        # (1 Hz) report: waited for, not slept on, so a loaded host only makes it slower.
        wait_for(
            lambda: all(dropped().get(name, 0) >= len(payloads) for name in PIPELINE),
            STATS_TIMEOUT_S,
            lambda: (
                f"every service's stats to count {len(payloads)} drops: {dropped()} "
                f"(no stats from {sorted(set(PIPELINE) - set(stats))})"
            ),
        )
        for name in PIPELINE:
            assert stack.procs[name].poll() is None, f"{name} died on malformed input"
            assert stack.is_alive(name)
        faults = fault_counters(
            board.report(time.time_ns())
        )  # what `teleop status` shows in yellow
        assert {k.split(":")[0] for k in faults} >= set(PIPELINE), faults
