"""``python -m services.sync`` as a real process over a real router: the targets' content."""

import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from common.bus import Bus
from schemas.keys import SessionKeys
from schemas.messages import (
    Command,
    CommandKind,
    RobotState,
    RobotStatus,
    RobotTarget,
    ServiceStats,
)
from teleop.bench.filters import make_increments
from tests.waiting import wait_for

pytestmark = pytest.mark.integration

ROBOT_P = np.array([0.45, 0.05, 0.35])
ROBOT_Q = (0.0, 1.0, 0.0, 0.0)


@pytest.mark.parametrize("filter_name,scale", [("paper", 1.0), ("best", 2.0)])
def test_sync_process_turns_increments_into_targets(
    router_endpoint, zsession, tmp_path, filter_name, scale
):
    keys = SessionKeys(f"sync_{filter_name}")
    log = open(tmp_path / "sync.log", "w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.sync",
            "-m",
            "client",
            "-e",
            router_endpoint,
            "--no-multicast-scouting",
            "--session",
            keys.session,
            "--filter",
            filter_name,
            "--scale",
            str(scale),
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        bus = Bus(zsession, "test")
        lock = threading.Lock()
        targets: list[RobotTarget] = []
        stats: list[ServiceStats] = []

        def on_target(m, _k):
            with lock:
                targets.append(m)

        bus.subscribe(keys.robot_target, RobotTarget, on_target)
        bus.subscribe(keys.stats("sync"), ServiceStats, lambda m, _k: stats.append(m))
        # block: the test counts every increment at the sync, so its own sends must not be dropped
        # when a loaded host leaves zenoh's queue full
        # (CongestionControl.DROP, the services' choice)
        state_pub, cmd_pub, inc_pub = (
            bus.publisher(k, block=True)
            for k in (keys.robot_state, keys.command, keys.arm_increment)
        )

        def publish_state():
            now = time.time_ns()
            state_pub.put(
                RobotState(
                    session=keys.session,
                    seq=0,
                    source_ts_ns=now,
                    measured_ts_ns=now,
                    joint_positions_rad=[0.0] * 7,
                    ee_position_m=tuple(ROBOT_P),
                    ee_quaternion=ROBOT_Q,
                    gripper_width_m=0.08,
                    status=RobotStatus.NOT_ENGAGED,
                    engaged=False,
                )
            )

        def latest():
            with lock:
                return targets[-1] if targets else None

        wait_for(lambda: latest() is not None, 30, "the first target", every=publish_state)
        first = latest()
        assert not first.engaged
        assert np.allclose(first.position_m, ROBOT_P) and np.allclose(first.quaternion, ROBOT_Q)

        # The operator's wrist: 40 samples of motion, then 250 at rest (the IMU keeps streaming;
        # best's acceleration state rings out after this abrupt stop: < 1 µm in 3-5 s).
        n_move, n_rest = 40, 250
        t = np.minimum(np.arange(n_move + n_rest), n_move - 1) * 0.02
        p_sw = np.column_stack([0.3 + 0.05 * t, -0.2 + 0.1 * np.sin(2 * t), 0.1 + 0.02 * t])
        q_f = np.column_stack(
            [np.cos(0.2 * t), np.sin(0.2 * t), np.zeros_like(t), np.zeros_like(t)]
        )
        start = time.time_ns() + 50_000_000
        increments = make_increments(
            p_sw, q_f, start + 20_000_000 * np.arange(len(t)), session=keys.session
        )

        inc_pub.put(increments[0])  # the reference, whether it arrives before or after ENGAGE
        cmd_pub.put(
            Command(
                session=keys.session, seq=0, source_ts_ns=time.time_ns(), kind=CommandKind.ENGAGE
            )
        )
        wait_for(lambda: latest().engaged, 10, "engaged")
        for inc in increments[1:]:
            time.sleep(max(0.0, (inc.source_ts_ns - time.time_ns()) / 1e9))
            inc_pub.put(inc)
        wait_for(
            lambda: latest().source_ts_ns == increments[-1].source_ts_ns,
            10,
            "the last increment applied",
        )
        time.sleep(0.3)  # a stale stream: the target holds
        with lock:
            seen = list(targets)

        # Content of every target: finite, unit quaternions, in order, one engage edge, no jump.
        for m in seen:
            assert (
                np.all(np.isfinite(m.position_m)) and abs(np.linalg.norm(m.quaternion) - 1) < 1e-9
            )
        assert [m.seq for m in seen] == sorted(m.seq for m in seen)
        engaged = np.array([m.engaged for m in seen])
        edge = int(np.argmax(engaged))
        assert engaged[edge:].all(), "stays engaged"
        np.testing.assert_allclose(seen[edge].position_m, ROBOT_P, atol=1e-12)
        # Eq. (16)-(17) summed: the robot moves scale times as far as the wrist, exactly once.
        final = seen[-1]
        np.testing.assert_allclose(
            final.position_m, ROBOT_P + scale * (p_sw[-1] - p_sw[0]), atol=1e-6
        )
        assert seen[-50].position_m == final.position_m, "holds once the stream has stopped"
        assert np.ptp(np.array([m.position_m for m in seen[edge:]]), axis=0).max() > 0.05, (
            "the target moved"
        )

        wait_for(
            lambda: stats and stats[-1].counters.get("increments_received", 0) == len(increments),
            5,
            lambda: (
                f"the stats to count every increment (of {len(increments)}; the last report's "
                f"counters: {stats[-1].counters if stats else None})"
            ),
        )
        counters = stats[-1].counters
        assert counters["increments_applied"] == len(increments) - 1  # increment 0 is the reference
        assert counters["engages"] == 1 and counters["targets_published"] > 0
        assert "control_tick" in stats[-1].timings_us
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            assert proc.wait(timeout=10) == 0, "clean shutdown on SIGTERM"
        finally:
            if proc.poll() is None:
                proc.kill()
            log.close()
