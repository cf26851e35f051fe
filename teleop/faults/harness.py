"""One running stack for the fault scenarios: the real processes,
the probe and the operator's clock.

Every service runs with ``TELEOP_IMPAIR=control=1`` (no impairment until a scenario asks for
one), the virtual operator with the ``ideal`` sensor profile (so every offset measured comes from
the fault, not from sensor noise or yaw drift) on a :class:`~teleop.faults.operator.FaultPath`.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from common.impair import Impairment
from schemas.keys import SessionKeys
from schemas.messages import CommandKind
from teleop.faults.checks import drift_m
from teleop.faults.operator import FaultPath, OperatorClock
from teleop.faults.probe import FaultProbe, LivelinessEvent
from teleop.stack import ServiceSpec, Stack
from teleop.up import PIPELINE, StackOptions

log = logging.getLogger("faults")
#: How often the harness lets the stack restart dead services while it waits [s].
WATCH_PERIOD_S = 0.05
#: The operator's path is this long; the stack is stopped when the scenarios are done [s].
PATH_DURATION_S = 400.0
#: The robot's engage after the operator's ENGAGE at 6.0 s of its script
#: (start-up of the stream) [s].
ENGAGE_TIMEOUT_S = 60.0
#: A clutch command the robot has not acted on after this is sent again [s].
CLUTCH_RETRY_S = 1.0
#: Start-up of the whole pipeline on a busy machine (imports of MuJoCo, Pinocchio, sklearn) [s].
START_TIMEOUT_S = 180.0


class FaultHarness:
    """Starts the stack (router, pipeline, operator) and offers scenarios a few primitives."""

    def __init__(
        self,
        log_dir: Path,
        session: str = "faults",
        path: FaultPath = FaultPath(),
        filter_name: str = "best",
        port: int = 0,
    ):
        self.path = path
        self.keys = SessionKeys(session)
        self.log_dir = log_dir
        log_dir.mkdir(parents=True, exist_ok=True)
        self.opts = StackOptions(
            session=session,
            path=path.write_csv(log_dir / "fault_path.csv", PATH_DURATION_S),
            # the ideal world's shoulder is fixed: no shoulder prior,
            # the bench scores fault handling
            profile="ideal",
            filter=filter_name,
            shoulder_rise_m_per_deg=0.0,
            duration_s=PATH_DURATION_S + 10.0,
            port=port,
            log_dir=log_dir,
            impair=Impairment(control=True),
        )
        self.specs: dict[str, ServiceSpec] = self.opts.specs_by_name()
        self.stack = Stack(session, port=port, log_dir=log_dir, env=self.opts.impair.to_env())
        self.probe: FaultProbe | None = None
        self.clock: OperatorClock | None = None
        self.engage_ns = 0
        self.home_m = np.zeros(3)  # robot TCP at the first engage [m]

    def __enter__(self) -> FaultHarness:
        self.stack.__enter__()
        try:
            self.probe = FaultProbe(self.stack.session, self.keys)
            self.stack.wait_alive(
                [self.stack.start(self.specs[name]) for name in PIPELINE], timeout_s=START_TIMEOUT_S
            )
            self.stack.start(self.specs["ingest"])
            self.clock = OperatorClock(
                self.probe.first_truth_ns(timeout_s=START_TIMEOUT_S),
                lambda: self.probe.newest_truth_ns,
            )
            self.engage_ns = self.wait_engaged(
                after_ns=self.clock.path_start_ns - 2_000_000_000, timeout_s=ENGAGE_TIMEOUT_S
            )
            robot = self.probe.robot()
            self.home_m = robot.p_m[int(np.argmax(robot.t_ns >= self.engage_ns))]
        except BaseException:
            self.stack.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stack.stop()
        self.save_recording()

    def save_recording(self) -> Path:
        """The probe's truth and robot samples, for a closer look at a failed scenario."""
        truth_t, truth_p = self.probe.truth()
        robot = self.probe.robot()
        path = self.log_dir / "probe.npz"
        np.savez_compressed(
            path,
            truth_t_ns=truth_t,
            truth_p_m=truth_p,
            robot_t_ns=robot.t_ns,
            robot_p_m=robot.p_m,
            robot_status=robot.status,
            robot_engaged=robot.engaged,
            robot_seq=robot.seq,
        )
        return path

    # -- waiting ----------------------------------------------------------------------------
    def sleep(self, seconds: float) -> None:
        """Sleep while the stack restarts whatever dies (as ``teleop up`` does)."""
        end = time.monotonic() + seconds
        while True:
            self.stack.watch_once()
            remaining = end - time.monotonic()
            if remaining <= 0:
                return
            time.sleep(min(WATCH_PERIOD_S, remaining))

    def wait_path(self, t_s: float, timeout_s: float = 120.0) -> None:
        """Until the operator has reached path time ``t_s``."""
        deadline = time.monotonic() + timeout_s
        while (ahead := t_s - self.clock.now_s()) > 0:
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"the operator did not reach path time {t_s:.2f} s (is it still running?)"
                )
            self.sleep(min(ahead, 0.02) if ahead < 0.1 else ahead - 0.05)

    def wait_robot_source(self, source_ns: int, timeout_s: float = 30.0) -> int:
        """Until an engaged robot state that derives from an operator sample at or after
        ``source_ns`` has arrived (the robot has had the operator's data up to then); returns the
        epoch time then. No error on timeout: the measurement then says what is missing."""
        deadline = time.monotonic() + timeout_s
        while self.probe.newest_robot_source_ns() < source_ns and time.monotonic() < deadline:
            self.sleep(0.02)
        return time.time_ns()

    def wait_engaged(self, after_ns: int, timeout_s: float, engaged: bool = True) -> int:
        """measured_ts_ns of the first robot state after ``after_ns`` whose ``engaged`` is as
        asked; TimeoutError if none comes."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            robot = self.probe.robot(since_ns=after_ns)
            hits = (robot.t_ns > after_ns) & (robot.engaged == engaged)
            if hits.any():
                return int(robot.t_ns[int(hits.argmax())])
            self.sleep(0.02)
        raise TimeoutError(
            f"the robot did not {'engage' if engaged else 'disengage'} within {timeout_s:.0f} s"
        )

    def wait_token(
        self, service: str, alive: bool, after_mono_ns: int, timeout_s: float
    ) -> LivelinessEvent | None:
        """The first PUT (alive) or DELETE of ``service``'s token after a monotonic time, restarting
        dead services meanwhile; None on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            event = self.probe.wait_liveliness(service, alive, after_mono_ns, timeout_s=0.0)
            if event is not None or time.monotonic() > deadline:
                return event
            self.sleep(WATCH_PERIOD_S)

    # -- acting -----------------------------------------------------------------------------
    def reengage(self) -> int:
        """The operator opens and closes the clutch; returns when the robot follows again (the
        measured time of its first engaged state) [epoch ns]."""
        released = self._clutch(CommandKind.DISENGAGE, engaged=False, after_ns=time.time_ns())
        return self._clutch(CommandKind.ENGAGE, engaged=True, after_ns=released)

    def _clutch(
        self, kind: CommandKind, engaged: bool, after_ns: int, timeout_s: float = 10.0
    ) -> int:
        """Send a clutch command until a robot state measured after ``after_ns`` shows it, as a
        person presses again when nothing happens (a command can be lost: the sessions restart
        in these scenarios); the measured time of that state."""
        deadline = time.monotonic() + timeout_s
        while True:
            # pressed at the operator's time: on a loaded host its samples arrive late, and sync
            # would wait for one sampled after a wall-clock stamp
            self.probe.command(kind, self.probe.newest_truth_ns)
            try:
                return self.wait_engaged(
                    after_ns, min(CLUTCH_RETRY_S, max(0.0, deadline - time.monotonic())), engaged
                )
            except TimeoutError:
                if time.monotonic() >= deadline:
                    raise
                log.warning(
                    "the robot did not respond to %s within %.1f s: again",
                    kind.value,
                    CLUTCH_RETRY_S,
                )

    def reengage_in_hold(self, attempts: int = 3) -> tuple[int, int, int]:
        """Re-engage during a hold (the operator still), as a person would; returns the epoch time
        of the first DISENGAGE, the measured time of the first engaged robot state and the index j
        of the hold it happened in (the move after it is the one to measure).

        The engagement must start from operator samples of the hold: sync references the newest
        increment, so a robot that engages only after the next move began (clutch commands slow
        on a loaded machine) starts with a reference off by the distance moved since. Then the
        operator tries again at the next hold.
        """
        path, clock = self.path, self.clock
        j = self.reengage_hold()
        first_cmd_ns = 0
        for _ in range(attempts):
            self.wait_path(path.move_end(j) + 0.3)
            first_cmd_ns = first_cmd_ns or time.time_ns()
            engaged_ns = self.reengage()
            source = self._engage_source_ns(engaged_ns)
            if (
                clock.epoch_ns(path.move_end(j) + 0.1)
                <= source
                <= clock.epoch_ns(path.hold_end(j) - 0.05)
            ):
                return first_cmd_ns, engaged_ns, j
            log.warning(
                "re-engaged from the operator's sample at path time %.2f s, outside hold %d "
                "(%.2f-%.2f s): again at the next hold",
                (source - clock.path_start_ns) / 1e9,
                j,
                path.move_end(j),
                path.hold_end(j),
            )
            j = path.next_hold(clock.now_s())
        raise TimeoutError(f"the robot did not re-engage during a hold in {attempts} attempts")

    def _engage_source_ns(self, engaged_ns: int, timeout_s: float = 2.0) -> int:
        """Source time of the first engaged robot state since ``engaged_ns`` that derives from an
        operator sample (the first ticks after an engage may carry none: source 0);
        0 if none comes."""
        deadline = time.monotonic() + timeout_s
        while True:
            robot = self.probe.robot(since_ns=engaged_ns)
            hit = robot.engaged & (robot.source_ns > 0)
            if hit.any() or time.monotonic() > deadline:
                return int(robot.source_ns[int(hit.argmax())]) if hit.any() else 0
            self.sleep(0.02)

    def wait_settled(
        self, timeout_s: float = 10.0, speed_m_s: float = 0.002, span_s: float = 0.1
    ) -> bool:
        """Until the robot has moved slower than ``speed_m_s`` for ``span_s`` (False on timeout):
        an operator re-engages a robot at rest, not one still catching up."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            now = time.time_ns()
            recent = self.probe.robot(since_ns=now - int(span_s * 1e9))
            if len(recent) >= 3 and drift_m(recent) < speed_m_s * span_s:
                return True
            self.sleep(0.02)
        return False

    def reengage_hold(self, candidates: int = 4) -> int:
        """The hold to re-engage in (index of the move before it).

        A robot that holds keeps its pose through the re-engage while the operator is at some
        corner of the square, and that difference stays as the robot's offset from the operator
        (a clutch works like lifting a mouse). Of the next ``candidates`` holds, take the one
        whose corner keeps the robot nearest its first engage pose, so that many faults in a row
        do not walk the arm towards its limits. A robot that already follows keeps its offset
        whatever we do: the first hold then.
        """
        first = self.path.next_hold(self.clock.now_s())
        robot = self.probe.robot(since_ns=time.time_ns() - 1_000_000_000)
        if not len(robot) or robot.engaged[-1]:
            return first

        def offset_m(j: int) -> float:
            corner = self.path.displacement(np.array([self.path.move_end(j) + 0.1]))[0]
            return float(np.linalg.norm(robot.p_m[-1] - self.home_m - corner))

        return min(range(first, first + candidates), key=offset_m)

    def next_move(self, margin_s: float = 0.3) -> int:
        """Index of the next move that starts at least ``margin_s`` from now."""
        return self.path.next_move(self.clock.now_s() + margin_s)
