"""Host 2 of Algorithm 1 without the network: inputs in, one robot target per control tick out.

Threads: the inputs' receiver (the node's control loop, or any thread) calls ``push_*``/``set_*``
(they only enqueue or store the latest value); the 250 Hz check loop calls ``check`` (drains the
queue into the clutch and the smoother); the 1 kHz control loop calls ``control``. One lock
serialises ``check`` and ``control``.

Target while disengaged: before the first ENGAGE it is the robot's latest measured pose; after a
DISENGAGE/ESTOP it holds where it was. Losing the robot (its liveliness token gone, or its
RobotState seq back to 0: a new process) opens the clutch like a DISENGAGE: the operator
engages again from wherever the new robot is. ENGAGE latches (p_R0, Q_R0) from the latest RobotState
(pending until one has arrived) and resets the smoother on the newest increment, so engaging
never makes the target jump; a new increment chain (prev_seq = −1) while engaged re-references
the smoother the same way, from the current target.

The engage happens at the instant the operator gave it (the command's source_ts_ns), not when it
arrived: the increments travel a longer path (Bluetooth, kinematics) than the command, so some
sampled before the engage may arrive after it. The reference is the newest increment sampled at or
after that instant; until one arrives the target holds at (p_R0, Q_R0). So motion the operator
made before engaging (e.g. moving the arm into position) never moves the robot. A command whose
clock runs ahead of the bands' is bounded: after ``engage_wait_s`` of waiting (arrival time) the
newest increment is the reference.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import Counter, deque
from typing import NamedTuple

from schemas.messages import ArmIncrement, Command, CommandKind, GripState, RobotState
from schemas.status import SyncStatus
from services.sync.clutch import Clutch, ClutchState
from services.sync.gripper import GripperLatch
from services.sync.smoother import Pose, Smoother
from services.sync.stream import IncrementStream, Verdict

log = logging.getLogger("sync")


class TargetPose(NamedTuple):
    """What a control tick publishes (the RobotTarget fields without the header)."""

    position_m: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    gripper_closed: bool
    engaged: bool
    source_ts_ns: int  # newest increment that influenced the pose; 0 if none has


def _log_sparsely(n: int) -> bool:
    """First few, then every 100th: a bad stream must not flood the log."""
    return n <= 5 or n % 100 == 0


class Synchroniser:
    """Clutch, engage latch, stream bookkeeping and gripper around one Smoother (see module doc)."""

    #: Longest wait for an increment sampled after the engage instant [s] (see the module doc).
    ENGAGE_WAIT_S = 1.0
    #: The arm's stream counts as alive (the operator operating) with an increment this recent [s]:
    #: two 50 Hz periods and a Bluetooth bunch.
    ARM_ALIVE_S = 0.1

    def __init__(
        self,
        smoother: Smoother,
        grip: GripperLatch | None = None,
        stream: IncrementStream | None = None,
        engage_wait_s: float = ENGAGE_WAIT_S,
    ):
        self.smoother = smoother
        self._engage_wait_ns = int(engage_wait_s * 1e9)
        self.clutch = Clutch()
        self.grip = grip or GripperLatch()
        self.stream = stream or IncrementStream()
        self.counts: Counter[str] = Counter()
        self._queue: deque[tuple[ArmIncrement | Command, int]] = (
            deque()
        )  # thread-safe append/popleft
        self._robot_pose: Pose | None = None
        self._robot_seq: int | None = (
            None  # seq of the newest RobotState: a drop means a new robot process
        )
        self._lock = threading.Lock()
        self._newest: ArmIncrement | None = None  # newest accepted increment: the engage reference
        self._awaiting_reference = False  # engaged, no increment sampled since the engage yet
        self._engage_source_ns = 0  # when the operator engaged (the command's source time)
        self._engage_recv_ns = 0  # when that command arrived
        self._latched: Pose | None = None  # (p_R0, Q_R0) of the current engagement
        self._hold: TargetPose | None = None  # the target held after disengaging
        self._last: TargetPose | None = None  # the last valid target
        self._faulted = False  # set by control (which must not log), reported by check
        self._grip_stale_reported = 0  # stale grip episodes already logged (control counts them)
        self._arm_alive_ns = int(self.ARM_ALIVE_S * 1e9)

    # -- inputs, any thread ----------------------------------------------------------------------
    def push_increment(self, increment: ArmIncrement, recv_ns: int) -> None:
        self._queue.append((increment, recv_ns))

    def push_command(self, command: Command, recv_ns: int) -> None:
        if command.kind in Clutch.COMMANDS or command.kind is CommandKind.RELEASE:
            self._queue.append((command, recv_ns))

    def set_robot_state(self, state: RobotState) -> None:
        restarted = self._robot_seq is not None and state.seq < self._robot_seq
        self._robot_seq = state.seq
        self._robot_pose = (state.ee_position_m, state.ee_quaternion)
        if restarted:  # a new robot process: its seq starts again at 0
            self.robot_lost("the robot restarted", state.measured_ts_ns)

    def robot_lost(self, reason: str, now_ns: int) -> None:
        """The robot process we drive died or was replaced: open the clutch (target holds).

        A restarted robot's arm is not where this engagement's targets assume (a simulation
        starts at its home pose); following them would send it straight to the old target.
        Holding is the only safe move until the operator engages again.
        """
        self._queue.append(
            (
                Command(
                    session="sync",
                    seq=0,
                    source_ts_ns=now_ns,
                    kind=CommandKind.DISENGAGE,
                    issuer=f"sync ({reason})",
                ),
                now_ns,
            )
        )

    def set_grip(self, grip: GripState, recv_ns: int) -> None:
        self.grip.update(grip.closed, recv_ns)

    @property
    def engaged(self) -> bool:
        return self.clutch.engaged

    def status(self, now_ns: int) -> SyncStatus:
        """What the target does now (schemas.status.SyncStatus); ``now_ns`` local receive time."""
        state, last = self.clutch.state, self.stream.last_recv_ns
        if state is ClutchState.ESTOPPED:
            return SyncStatus.ESTOP
        if self._robot_pose is None:
            return SyncStatus.WAITING
        if state is ClutchState.PENDING or (
            state is ClutchState.ENGAGED and self._awaiting_reference
        ):
            return SyncStatus.ENGAGING
        if state is ClutchState.ENGAGED:
            alive = last is not None and now_ns - last <= self._arm_alive_ns
            return SyncStatus.FOLLOWING if alive else SyncStatus.HOLDING
        return SyncStatus.DISENGAGED

    # -- 250 Hz check loop -----------------------------------------------------------------------
    def check(self) -> None:
        """Take everything received since the last check, in arrival order."""
        with self._lock:
            if self._faulted:
                self._faulted = False
                log.error("non-finite target: clutch opened, holding the last valid target")
            if self.grip.stale_episodes != self._grip_stale_reported:
                self._grip_stale_reported = self.grip.stale_episodes
                if _log_sparsely(self._grip_stale_reported):
                    log.warning(
                        "grasp decisions stopped while the arm's increments keep "
                        "coming: the gripper holds its last state (stale episode %d)",
                        self._grip_stale_reported,
                    )
            while self._queue:
                item, recv_ns = self._queue.popleft()
                if isinstance(item, Command):
                    self._on_command(item, recv_ns)
                else:
                    self._on_increment(item, recv_ns)
            self._try_latch()

    def _on_command(self, command: Command, recv_ns: int) -> None:
        self.counts["commands"] += 1
        if command.kind is CommandKind.RELEASE:  # the gripper's, not the clutch's
            self.grip.update(
                False, recv_ns
            )  # as if a decision 'open' had come: the next real one rules
            self.counts["releases"] += 1
            log.info("release from %s: gripper open until the next grasp decision", command.issuer)
            return
        before = self.clutch.command(command.kind)
        after = self.clutch.state
        if before is not ClutchState.PENDING and after is ClutchState.PENDING:
            self._engage_source_ns, self._engage_recv_ns = command.source_ts_ns, recv_ns
        if before is ClutchState.ENGAGED and after is not ClutchState.ENGAGED:
            self._hold_last()
            log.info("%s from %s: disengaged, target holds", command.kind.value, command.issuer)
        elif command.kind is CommandKind.ENGAGE and after is ClutchState.ESTOPPED:
            log.warning("engage from %s refused: e-stop latched, send reset first", command.issuer)
        elif before is not after:
            log.info(
                "%s from %s: %s -> %s",
                command.kind.value,
                command.issuer,
                before.value,
                after.value,
            )
        self._try_latch()

    def _hold_last(self) -> None:
        """The clutch opened: from now on the target holds the last one, not engaged."""
        self._hold = None if self._last is None else self._last._replace(engaged=False)
        self._awaiting_reference = False

    def _try_latch(self) -> None:
        if self.clutch.state is not ClutchState.PENDING or self._robot_pose is None:
            return
        self._latched = self._robot_pose
        self.clutch.latch()
        self.counts["engages"] += 1
        self._awaiting_reference = (
            self._newest is None or self._newest.source_ts_ns < self._engage_source_ns
        )
        if not self._awaiting_reference:
            self.smoother.reset(*self._latched, self._newest)
        p, q = self._latched
        log.info(
            "engaged at p_R0 = [%.4f %.4f %.4f] m, Q_R0 = [%.4f %.4f %.4f %.4f]%s",
            *p,
            *q,
            " (waiting for the first increment sampled since)" if self._awaiting_reference else "",
        )

    def _sampled_before_engage(self, increment: ArmIncrement, recv_ns: int) -> bool:
        """Sampled before the engage instant, and still worth waiting for a later one."""
        return (
            increment.source_ts_ns < self._engage_source_ns
            and recv_ns - self._engage_recv_ns < self._engage_wait_ns
        )

    def _on_increment(self, increment: ArmIncrement, recv_ns: int) -> None:
        verdict = self.stream.classify(increment.seq, increment.prev_seq, recv_ns)
        if not verdict.accepted:
            n = self.stream.counts[verdict.value]
            if _log_sparsely(n):
                log.warning("dropped increment seq %d (%s, #%d)", increment.seq, verdict.value, n)
            return
        if verdict is Verdict.GAP and _log_sparsely(self.stream.counts["gap"]):
            log.warning(
                "gap before increment seq %d: %d lost so far",
                increment.seq,
                self.stream.counts["lost"],
            )
        self._newest = increment
        if not self.clutch.engaged or (
            self._awaiting_reference and self._sampled_before_engage(increment, recv_ns)
        ):
            self.smoother.track(increment)
            return
        if self._awaiting_reference or verdict is Verdict.RESTART:
            # A new reference: the motion after it moves the target from where it is now.
            if self._awaiting_reference or self._last is None or not self._last.engaged:
                current = self._latched  # no tick has shown a pose of this engagement yet
            else:
                current = (self._last.position_m, self._last.quaternion)
            self.smoother.track(increment)
            self.smoother.reset(*current, increment)
            self._awaiting_reference = False
            if verdict is Verdict.RESTART:
                log.info("new increment chain at seq %d: re-referenced the target", increment.seq)
            return
        self.smoother.add(increment)
        self.counts["applied"] += 1

    # -- 1 kHz control loop ----------------------------------------------------------------------
    def control(self, now_ns: int) -> TargetPose | None:
        """The target of this tick; None while there is nothing safe to publish
        (no robot pose yet)."""
        with self._lock:
            if self.clutch.engaged:
                if self._awaiting_reference:
                    p, q = self._latched
                    ts = 0
                else:
                    p, q = self.smoother.tick(now_ns)
                    ts = self.smoother.source_ts_ns
            elif self._hold is not None:
                target = self._hold._replace(gripper_closed=self._gripper(now_ns))
                self._last = target
                return target
            elif self._robot_pose is not None:
                p, q = self._robot_pose
                ts = 0
            else:
                return None
            if not all(map(math.isfinite, p + q)):
                self.counts["non_finite"] += 1
                self._faulted = True
                self.clutch.fault()
                self._hold_last()
                return self._hold
            target = TargetPose(p, q, self._gripper(now_ns), self.clutch.engaged, ts)
            self._last = target
            return target

    def _gripper(self, now_ns: int) -> bool:
        last = self.stream.last_recv_ns
        return self.grip.closed(
            now_ns, operating=last is not None and now_ns - last <= self._arm_alive_ns
        )

    def counters(self) -> dict[str, int]:
        """For ServiceStats: increments received/applied/late/…, commands, engages."""
        with self._lock:
            out = {f"increments_{k}": v for k, v in self.stream.counts.items()}
            out["increments_applied"] = self.counts["applied"]
            out.update({k: v for k, v in self.counts.items() if k != "applied"})
            out["engaged"] = int(self.clutch.engaged)
            out["grip_stale_episodes"] = self.grip.stale_episodes
        return out
