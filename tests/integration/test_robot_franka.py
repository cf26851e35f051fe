"""The robot service's franka backend against franky-sim: real processes,
the real libfranka protocol.

One simulated FR3 (sim/franky_server.py, on a free loopback address, with a Cartesian reflex floor
at z = REFLEX_Z_M) and one robot service (``--backend franka``) over a real router serve every test
of this module in turn; a test drives the service as the sync would (RobotTarget at 1 kHz, Command)
and reads its RobotState and stats. Nothing mocks franky: libfranka talks to the simulator over TCP
and UDP exactly as to an arm.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from common.bus import Bus
from common.rate import request_realtime
from schemas.keys import SessionKeys
from schemas.messages import (
    Command,
    CommandKind,
    RobotState,
    RobotStatus,
    RobotTarget,
    ServiceStats,
)
from teleop.stack import ServiceSpec, Stack
from tests.waiting import wait_for

pytestmark = pytest.mark.integration
SESSION = "franka_test"
START_TCP_M = (0.40, 0.0, 0.30)
#: The simulated arm's reflex floor [m]: the flange below it aborts the motion (a Cartesian reflex).
#: The TCP is 0.1034 m below the flange, pointing down: the reflex comes with the TCP at z < 0.05 m,
#: inside the bridge's workspace box (z >= 0.03), so the bridge itself does not stop it first.
REFLEX_Z_M = 0.15


class Driver:
    """Publishes targets at 1 kHz (a function of time, or a fixed pose)
    and records the robot's states."""

    def __init__(self, stack: Stack):
        self.keys = SessionKeys(SESSION)
        self.bus = Bus(stack.session, "test")
        self.states: list[RobotState] = []
        self.stats: list[ServiceStats] = []
        self._lock = threading.Lock()
        self.bus.subscribe(self.keys.robot_state, RobotState, self._on_state)
        self.bus.subscribe(
            self.keys.stats("robot"), ServiceStats, lambda m, _k: self.stats.append(m)
        )
        self._targets = self.bus.publisher(self.keys.robot_target)
        self._commands = self.bus.publisher(self.keys.command)
        self._seq = 0
        self._path = None  # t [s] -> position, or None: send nothing
        self.engaged = True
        self.gripper_closed = False
        self.quaternion = None
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_state(self, msg: RobotState, _key) -> None:
        with self._lock:
            self.states.append(msg)

    @property
    def last(self) -> RobotState:
        with self._lock:
            return self.states[-1]

    def tcp(self) -> np.ndarray:
        return np.array(self.last.ee_position_m)

    def states_since(self, t_ns: int) -> list[RobotState]:
        with self._lock:
            return [s for s in self.states if s.measured_ts_ns >= t_ns]

    def follow(self, path, engaged: bool = True) -> None:
        """Targets from now on: ``path(t)`` [m, base frame], t [s] from this call; None:
        stop sending."""
        self._t0 = time.monotonic()
        self.engaged = engaged
        self._path = path

    def command(
        self, kind: CommandKind, until=None, timeout_s: float = 5.0, what: str = ""
    ) -> None:
        """Send ``kind``; with ``until``, again every 0.1 s until it holds, as ``teleop estop`` does
        (a command is a sample like any other: one can be lost)."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._commands.put(
                Command(
                    session=SESSION, seq=0, source_ts_ns=time.time_ns(), kind=kind, issuer="test"
                )
            )
            if until is None:
                return
            for _ in range(10):
                if until():
                    return
                time.sleep(0.01)
            if time.monotonic() > deadline:
                pytest.fail(
                    f"timed out waiting for {what or kind.value} (status {self.last.status.name})"
                )

    def engage_here(self) -> np.ndarray:
        """A fresh engagement where the TCP is (as the sync latches one): disengaged targets,
        then engaged."""
        here = self.tcp()
        self.follow(lambda t: here, engaged=False)
        time.sleep(0.1)
        self.follow(lambda t: here)
        wait_for(lambda: self.last.engaged, 5, lambda: f"engaged (status {self.last.status.name})")
        return here

    def _run(self) -> None:
        request_realtime()  # as the sync's control loop, which publishes the targets in the stack
        next_t = time.monotonic()
        while not self._stop.is_set():
            path = self._path
            if path is not None and self.quaternion is not None:
                p = path(time.monotonic() - self._t0)
                self._seq += 1
                self._targets.put(
                    RobotTarget(
                        session=SESSION,
                        seq=self._seq,
                        source_ts_ns=time.time_ns(),
                        position_m=tuple(float(c) for c in p),
                        quaternion=self.quaternion,
                        gripper_closed=self.gripper_closed,
                        engaged=self.engaged,
                    )
                )
            next_t += 0.001
            time.sleep(max(0.0, next_t - time.monotonic()))

    def counter(self, name: str) -> int:
        return self.stats[-1].counters.get(name, 0) if self.stats else 0

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


@pytest.fixture(scope="module")
def franka(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("franka")
    with Stack(SESSION, log_dir=log_dir) as stack:
        host = stack.start_franky_sim(reflex_z_min_m=REFLEX_Z_M)
        robot = ServiceSpec(
            "robot",
            [
                "--backend",
                "franka",
                "--robot-ip",
                host,
                "--start-tcp",
                ",".join(map(str, START_TCP_M)),
            ],
            restart=False,
        )
        stack.wait_alive([stack.start(robot)], timeout_s=90)
        driver = Driver(stack)
        wait_for(lambda: len(driver.states) > 5, 30, "the first robot states")
        driver.quaternion = driver.last.ee_quaternion
        yield driver
        driver.close()
        assert stack.procs["robot"].poll() is None, f"the robot service died; see {log_dir}"


def _line(start, delta, duration_s):
    """A minimum-jerk line from ``start`` by ``delta`` [m] in ``duration_s``."""
    start, delta = np.asarray(start), np.asarray(delta)

    def at(t):
        s = min(max(t / duration_s, 0.0), 1.0)
        return start + delta * (10 * s**3 - 15 * s**4 + 6 * s**5)

    return at


def _distance_to_segment(p, a, b) -> float:
    ab = b - a
    s = np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + s * ab)))


def test_a_10cm_line_is_drawn_within_5mm(franka):
    start = franka.engage_here()
    goal = start + np.array([0.0, 0.10, 0.0])
    t0 = time.time_ns()
    franka.follow(_line(start, goal - start, 2.0))
    time.sleep(3.0)
    path = [np.array(s.ee_position_m) for s in franka.states_since(t0)]
    assert len(path) > 200, "RobotState at 100 Hz"
    off = [_distance_to_segment(p, start, goal) for p in path]
    assert max(off) < 0.005, (
        f"{max(off) * 1e3:.1f} mm off the line at {path[int(np.argmax(off))].round(4)}"
    )
    assert np.linalg.norm(path[-1] - goal) < 0.005
    assert franka.last.status is RobotStatus.OK and franka.last.engaged


def test_a_stale_target_stream_holds_the_arm_within_100ms(franka):
    start = franka.engage_here()
    franka.follow(_line(start, [0.0, -0.08, 0.0], 1.0))
    time.sleep(0.5)  # moving at its fastest
    franka.follow(None)  # the sync is gone
    stopped = time.time_ns()
    wait_for(lambda: franka.last.status is RobotStatus.STALE_TARGET, 2, "STALE_TARGET")
    stale = [s for s in franka.states_since(stopped) if s.status is RobotStatus.STALE_TARGET]
    assert (
        stale[0].measured_ts_ns - stopped
    ) / 1e9 < 0.1 + 0.05  # the watchdog, plus one state period and the bus
    time.sleep(0.5)
    held = franka.tcp()
    time.sleep(0.5)
    assert np.linalg.norm(franka.tcp() - held) < 1e-3, "holding"


def test_estop_holds_and_reset_leaves_it_disengaged(franka):
    start = franka.engage_here()
    franka.follow(_line(start, [0.0, 0.06, 0.0], 1.0))
    time.sleep(0.4)
    franka.command(CommandKind.ESTOP, lambda: franka.last.status is RobotStatus.ESTOP, what="ESTOP")
    time.sleep(0.3)
    held = franka.tcp()
    for _ in range(5):  # refused under an e-stop
        franka.command(CommandKind.ENGAGE)
        time.sleep(0.1)
    assert franka.last.status is RobotStatus.ESTOP and np.linalg.norm(franka.tcp() - held) < 1e-3
    franka.command(
        CommandKind.RESET,
        lambda: franka.last.status is RobotStatus.NOT_ENGAGED,
        what="NOT_ENGAGED after RESET",
    )
    assert not franka.last.engaged
    franka.engage_here()
    wait_for(lambda: franka.last.status is RobotStatus.OK, 2, "following again")


def test_a_reflex_is_reported_latched_and_recovered_on_reset(franka):
    start = franka.engage_here()
    faults = franka.counter("robot_faults")
    down = np.array(
        [start[0], start[1], 0.04]
    )  # inside the workspace box, below the arm's reflex floor
    franka.follow(_line(start, down - start, 1.5))
    wait_for(
        lambda: franka.last.status is RobotStatus.ROBOT_FAULT,
        5,
        lambda: f"ROBOT_FAULT (status {franka.last.status.name}, tcp {franka.tcp().round(3)})",
    )
    assert franka.tcp()[2] > 0.04, "the reflex stopped the arm before the target"
    wait_for(
        lambda: franka.counter("robot_faults") == faults + 1,
        3,
        "the fault counted in the robot's stats",
    )
    franka.follow(lambda t: start, engaged=False)
    time.sleep(0.1)
    franka.follow(lambda t: start)
    time.sleep(0.5)
    assert franka.last.status is RobotStatus.ROBOT_FAULT and not franka.last.engaged, (
        "latched until RESET"
    )
    franka.command(
        CommandKind.RESET,
        lambda: franka.last.status is RobotStatus.NOT_ENGAGED,
        what="recovered: NOT_ENGAGED",
    )
    here = franka.engage_here()
    franka.follow(_line(here, start - here, 1.5))
    time.sleep(2.0)
    assert np.linalg.norm(franka.tcp() - start) < 0.005 and franka.last.status is RobotStatus.OK


def test_the_gripper_closes_on_a_grasp_decision_and_opens_on_release(franka):
    franka.engage_here()
    assert franka.last.gripper_width_m > 0.03
    franka.gripper_closed = True
    wait_for(
        lambda: franka.last.gripper_width_m < 0.005,
        5,
        lambda: f"the gripper closed (width {franka.last.gripper_width_m:.4f} m)",
    )
    franka.gripper_closed = False
    wait_for(
        lambda: franka.last.gripper_width_m > 0.07,
        5,
        lambda: f"the gripper opened (width {franka.last.gripper_width_m:.4f} m)",
    )
