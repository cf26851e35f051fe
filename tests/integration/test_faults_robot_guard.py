"""The robot service's own defences, as a real process on a real router.

- start-up guard: a (re)started robot that finds an engaged target stream (an engagement latched
  from the previous process's arm) does not follow it, not even after an ENGAGE command, until
  the stream shows a new engagement (engaged False, then True);
- seq and staleness checks: replayed (stale), reordered (older seq) and stale-source targets are
  counted and dropped with a log line; none moves the robot, and when nothing else comes the
  watchdog reports STALE_TARGET.
"""

from __future__ import annotations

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
from tests.franky_sim import BACKENDS, robot_backend_args
from tests.waiting import wait_for

pytestmark = pytest.mark.integration
SESSION = "robot_guard_test"
KEYS = SessionKeys(SESSION)


@pytest.fixture(params=BACKENDS)
def robot(request, router_endpoint, tmp_path):
    """The robot service on each backend (franka: against a franky-sim FR3 over loopback)."""
    log_path = tmp_path / "robot.log"
    with robot_backend_args(request.param, tmp_path) as backend, open(log_path, "w") as log:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "services.robot",
                "-m",
                "client",
                "-e",
                router_endpoint,
                "--no-multicast-scouting",
                "--session",
                SESSION,
                *backend,
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        proc.log_path = log_path
        # at rest: MuJoCo's PD holds to a micrometre; franky-sim's FR3 settles under a soft joint
        # impedance, with friction, as its hand opens (measured 0.18 mm)
        proc.hold_tolerance_m = 1e-4 if request.param == "mujoco" else 1e-3
        yield proc
        proc.kill()
        proc.wait(10)


class Observer:
    """The robot's states and stats as they arrive."""

    def __init__(self, bus: Bus):
        self._lock = threading.Lock()
        self.states: list[RobotState] = []
        self.stats: list[ServiceStats] = []
        bus.subscribe(KEYS.robot_state, RobotState, self._on_state)
        bus.subscribe(KEYS.stats("robot"), ServiceStats, lambda m, _k: self.stats.append(m))

    def _on_state(self, m: RobotState, _k: str) -> None:
        with self._lock:
            self.states.append(m)

    def since(self, t_ns: int) -> list[RobotState]:
        with self._lock:
            return [s for s in self.states if s.measured_ts_ns >= t_ns]

    @property
    def last(self) -> RobotState:
        with self._lock:
            return self.states[-1]

    def counter(self, name: str) -> int:
        return self.stats[-1].counters.get(name, 0) if self.stats else 0


def _moved_m(states: list[RobotState], origin) -> float:
    return max(float(np.linalg.norm(np.array(s.ee_position_m) - origin)) for s in states)


def test_a_robot_that_finds_an_engagement_and_stale_targets_holds(robot, zsession):
    bus = Bus(zsession, "test")
    seen = Observer(bus)
    wait_for(lambda: len(seen.states) > 5, 60, "the first robot states")
    home = np.array(seen.last.ee_position_m)
    quaternion = seen.last.ee_quaternion
    pub = bus.publisher(KEYS.robot_target)
    seq = 0

    def target(position, engaged=True, source_age_s=0.0) -> RobotTarget:
        nonlocal seq
        seq += 1
        return RobotTarget(
            session=SESSION,
            seq=seq,
            source_ts_ns=time.time_ns() - int(source_age_s * 1e9),
            position_m=tuple(position),
            quaternion=quaternion,
            gripper_closed=False,
            engaged=engaged,
        )

    def stream(seconds, position, **kw):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pub.put(target(position, **kw))
            time.sleep(0.005)

    # 1. the previous process's engagement: 5 cm away, engaged all along, and an ENGAGE command
    old_goal = home + [0.05, 0.0, 0.0]
    t0 = time.time_ns()
    stream(0.5, old_goal)
    bus.publisher(KEYS.command).put(
        Command(
            session=SESSION,
            seq=0,
            source_ts_ns=time.time_ns(),
            kind=CommandKind.ENGAGE,
            issuer="test",
        )
    )
    stream(0.7, old_goal)
    held = seen.since(t0)
    assert _moved_m(held, home) < robot.hold_tolerance_m, (
        "a restarted robot followed an engagement it did not start with"
    )
    assert all(s.status is RobotStatus.NOT_ENGAGED and not s.engaged for s in held[5:])

    # 2. a fresh engagement from where the arm is: followed
    goal = home + [0.0, 0.03, 0.0]
    stream(0.1, home, engaged=False)
    stream(1.5, goal)
    wait_for(
        lambda: np.linalg.norm(np.array(seen.last.ee_position_m) - goal) < 0.003,
        10,
        "tracking the fresh goal",
    )
    assert seen.last.engaged

    # 3. replayed targets (published 0.5 s ago), a reordered one and stale-source ones: none used
    t1 = time.time_ns()
    at = np.array(seen.last.ee_position_m)
    away = goal + [0.0, 0.0, 0.05]
    for _ in range(200):
        replay = target(away).model_copy(update={"publish_ts_ns": time.time_ns() - 500_000_000})
        zsession.put(KEYS.robot_target, replay.model_dump_json())
        time.sleep(0.002)
    fresh = target(at)
    pub.put(fresh)  # stamps fresh.publish_ts_ns; then one from before it, overtaken on the way
    older = fresh.model_copy(
        update={
            "seq": fresh.seq - 1,
            "publish_ts_ns": fresh.publish_ts_ns - 1_000_000,
            "position_m": tuple(away),
        }
    )
    zsession.put(KEYS.robot_target, older.model_dump_json())
    stream(0.3, away, source_age_s=5.0)  # derived from a sample 5 s old: the chain has stalled
    wait_for(lambda: seen.last.status is RobotStatus.STALE_TARGET, 5, "STALE_TARGET")
    assert (
        _moved_m(seen.since(t1), at) < 2e-3
    )  # only the braking from where the fresh stream left it
    wait_for(
        lambda: (
            len(seen.stats)
            and seen.stats[-1].publish_ts_ns > time.time_ns() - 900_000_000
            and seen.counter("targets_dropped_stale_source") > 0
        ),
        5,
        "the robot's stats after the drops",
    )
    assert seen.counter("targets_dropped_stale") >= 200
    assert seen.counter("targets_dropped_out_of_order") >= 1
    assert robot.poll() is None, "the robot died"
    log = robot.log_path.read_text()
    for reason in ("stale", "out_of_order", "stale_source"):
        assert f"on {KEYS.robot_target}: {reason} (#1)" in log, log
