"""Target governor: from the incoming RobotTarget stream to the TCP pose the IK may track.

Behaviours, each with its RobotStatus (the most severe active one is reported):

- start-up guard (NOT_ENGAGED): no motion until a valid target with ``engaged`` arrives; a robot
  service process (which may be a restarted one) also calls
  :meth:`TargetGovernor.require_fresh_engage`: the targets already flowing may belong to an
  engagement latched from an earlier process's arm, so it holds until the target stream shows a new
  engagement (``engaged`` False, then True);
- clutch (NOT_ENGAGED): ``engaged`` False, or a DISENGAGE command -> brake smoothly to a hold;
  when following resumes, the commanded pose starts from where it is, at rest, so the robot
  cannot jump;
- workspace box (WORKSPACE_LIMIT): target positions are clipped to the box (Σ_MB);
- speed and acceleration limits (SPEED_LIMITED when the command lags the target by more than a
  tolerance): the commanded pose approaches the target with bounded speed and acceleration
  (:mod:`services.robot.motion`), so a target jump moves the robot smoothly;
- stale-target watchdog (STALE_TARGET): no new target for ``stale_timeout_s`` -> brake to a hold;
- invalid targets (INVALID_TARGET): non-finite, non-unit quaternion or absurdly far targets are
  rejected and never reach the IK; the previous target stays in use;
- e-stop (ESTOP): an ESTOP command latches a hold at the pose the robot has reached; RESET
  clears it and leaves the robot disengaged until an ENGAGE command or a rising edge of
  ``engaged`` (a target with ``engaged`` False, then one with True).

Before any of that, :class:`TargetStream` drops targets that arrive out of order or stale (seq and
timestamps, checked on arrival); a dropped target does not feed the watchdog, so drops that
persist end in STALE_TARGET.

Times are seconds of a monotonic clock supplied by the caller (no clock is read here).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from common.quaternion import rotation_matrix
from schemas.messages import QUATERNION_NORM_TOLERANCE, CommandKind, RobotStatus, RobotTarget
from services.robot.goal_velocity import GoalVelocity
from services.robot.motion import AchievedPose, LimitedPose
from services.robot.orientation_mapping import OrientationMapping
from services.robot.params import CONTROL_PERIOD_S, RobotParams


@dataclass(slots=True)
class Goal:
    """A validated target: where the TCP should go (Σ_MB) and the gripper/clutch state."""

    position: np.ndarray  # [m], (3,)
    rotation: np.ndarray  # 3×3
    gripper_closed: bool
    engaged: bool
    source_ts_ns: int
    received_s: float


def goal_from_target(target: RobotTarget, received_s: float, max_distance_m: float) -> Goal | None:
    """The target as a Goal, or None if it must be rejected."""
    # plain float math: this runs for every 1 kHz target, numpy on 3- and 4-vectors cost 3x as much
    # (28 vs 9 µs)
    position, q = target.position_m, target.quaternion
    if not all(map(math.isfinite, (*position, *q))):
        return None
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return None
    if math.sqrt(sum(c * c for c in position)) > max_distance_m:
        return None
    return Goal(
        np.array(position, dtype=float),
        rotation_matrix([c / norm for c in q]),
        bool(target.gripper_closed),
        bool(target.engaged),
        int(target.source_ts_ns),
        received_s,
    )


@dataclass(slots=True)
class GovernorOutput:
    position: np.ndarray  # commanded TCP position [m, Σ_MB]
    rotation: np.ndarray  # commanded TCP orientation, 3×3
    twist: np.ndarray  # its velocity: linear [m/s], angular [rad/s], Σ_MB, (6,)
    gripper_closed: bool
    status: RobotStatus
    engaged: bool  # the robot is following targets
    source_ts_ns: int | None  # source time of the newest accepted target


class TargetGovernor:
    """Turns targets and commands into a safe commanded TCP pose, one tick at a time."""

    def __init__(self, params: RobotParams, position: np.ndarray, rotation: np.ndarray):
        self.params = params
        self.pose = LimitedPose(
            position,
            rotation,
            params.ee_speed_limit_m_s,
            params.ee_accel_limit_m_s2,
            params.ee_angular_speed_limit_rad_s,
            params.ee_angular_accel_limit_rad_s2,
            CONTROL_PERIOD_S,
        )
        self._box_min = np.array(params.workspace_min_m)
        self._box_max = np.array(params.workspace_max_m)
        self.orientation = OrientationMapping(params.orientation_mode, params.orientation_scale)
        self.goal_velocity = (
            GoalVelocity(params.goal_velocity_time_constant_s)
            if params.goal_velocity_feedforward
            else None
        )
        self.goal: Goal | None = None
        self.estopped = False
        self.needs_engage = False  # after RESET or DISENGAGE: wait for a new engage
        self._needs_edge = False  # only a rising edge of `engaged` ends the wait (start-up guard)
        self.last_target_invalid = False
        self.gripper_closed = False

    # -- inputs --------------------------------------------------------------------------------
    def receive(self, target: RobotTarget, now_s: float) -> bool:
        """Offer a new target that arrived at ``now_s``; False (and INVALID_TARGET) if rejected."""
        return self.accept(goal_from_target(target, now_s, self.params.max_target_distance_m))

    def accept(self, goal: Goal | None) -> bool:
        """Offer a target already converted by :func:`goal_from_target` (None: it was invalid)."""
        if goal is None:
            self.last_target_invalid = True
            return False
        self.last_target_invalid = False
        if not goal.engaged:
            self.needs_engage = self._needs_edge = False  # the next engaged target is a rising edge
        self.goal = goal
        return True

    def command(self, kind: CommandKind) -> None:
        if kind is CommandKind.ESTOP:
            self.estopped = True
        elif kind is CommandKind.RESET:
            if self.estopped:
                self.estopped = False
                self.needs_engage = True
        elif kind is CommandKind.ENGAGE:
            self.needs_engage = self._needs_edge
        elif kind is CommandKind.DISENGAGE:
            self.needs_engage = True
        elif kind is CommandKind.RELEASE and not self.estopped:
            # Also while holding (the gripper follows targets only while following): the operator's
            # explicit release of a gripper that held when the grasp decisions stopped. An e-stop
            # moves nothing, the fingers included.
            self.gripper_closed = False

    def require_fresh_engage(self) -> None:
        """Start-up guard of a robot service: hold until the target stream shows a new engagement.

        A restarted robot process (its arm at the home pose) may receive targets of an engagement
        its publisher latched from the previous process's arm; following them would drive the arm
        to where the old one was. Only a target with ``engaged`` False followed by one with True
        proves the publisher has engaged anew, from this arm's pose (sync latches p_R0 from the
        robot's state on ENGAGE). An ENGAGE command alone does not end this wait: it may reach the
        robot before the publisher has re-engaged, or the publisher may ignore it.
        """
        self.needs_engage = self._needs_edge = True

    # -- one tick ------------------------------------------------------------------------------
    def update(self, now_s: float, achieved: AchievedPose) -> GovernorOutput:
        """The commanded TCP pose for this tick, given what the IK achieved last tick."""
        p = self.params
        status = RobotStatus.OK
        following = False
        if self.estopped:
            self.pose.hold_at(achieved.position, achieved.rotation)
            self._release()
            status = RobotStatus.ESTOP
        else:
            if achieved.limited:
                self.pose.sync(achieved)
            goal = self.goal
            if goal is None or not goal.engaged or self.needs_engage:
                self.pose.brake(p.stop_decel_m_s2, p.stop_angular_decel_rad_s2)
                self._release()
                status = RobotStatus.NOT_ENGAGED
            elif now_s - goal.received_s > p.stale_timeout_s:
                self.pose.brake(p.stop_decel_m_s2, p.stop_angular_decel_rad_s2)
                if self.goal_velocity is not None:
                    self.goal_velocity.reset()
                status = RobotStatus.STALE_TARGET
            else:
                following = True
                status = self._follow(goal)
        if self.last_target_invalid:
            status = max(status, RobotStatus.INVALID_TARGET)
        pose = self.pose
        return GovernorOutput(
            pose.position,
            pose.rotation,
            np.concatenate([pose.velocity, pose.angular_velocity]),
            self.gripper_closed,
            status,
            following,
            self.goal.source_ts_ns if self.goal is not None else None,
        )

    def _release(self) -> None:
        """Not following: a new engagement maps its orientation from its own start, from rest."""
        self.orientation.release()
        if self.goal_velocity is not None:
            self.goal_velocity.reset()

    def _follow(self, goal: Goal) -> RobotStatus:
        status = RobotStatus.OK
        position = np.minimum(np.maximum(goal.position, self._box_min), self._box_max)
        if (position != goal.position).any():
            status = RobotStatus.WORKSPACE_LIMIT
        rotation = self.orientation.apply(goal.rotation)
        velocity = self.goal_velocity
        if velocity is None:
            lag_m, lag_rad = self.pose.approach(position, rotation)
        else:
            velocity.update(position, rotation, goal.received_s)
            lag_m, lag_rad = self.pose.approach(
                position, rotation, velocity.linear, velocity.angular
            )
        self.gripper_closed = goal.gripper_closed
        if status is RobotStatus.OK and (
            lag_m > self.params.lag_tolerance_m or lag_rad > self.params.lag_tolerance_rad
        ):
            status = RobotStatus.SPEED_LIMITED
        return status


class TargetStream:
    """Order and freshness of the RobotTarget stream, judged on arrival
    (before :meth:`TargetGovernor.accept`).

    A target is dropped (and counted by reason) when it is

    - ``out_of_order``: its seq is not newer than the newest accepted one's and neither is its
      publish time (a duplicate, a reordered or a replayed target). A seq that starts again with
      a newer publish time is a restarted publisher and is accepted;
    - ``stale``: its publish time is more than ``target_max_age_s`` before its arrival (held up
      on the way, or replayed);
    - ``stale_source``: it is engaged and the sensor sample it derives from (``source_ts_ns``; 0
      means none, e.g. a target latched before the first increment) is more than
      ``target_max_source_age_s`` old: the chain from the bands has stalled.

    Times are epoch nanoseconds: publisher and robot clocks must agree well within the limits
    (one host, or NTP/PTP between hosts).
    """

    REASONS = ("out_of_order", "stale", "stale_source")

    def __init__(self, params: RobotParams):
        self._max_age_ns = int(params.target_max_age_s * 1e9)
        self._max_source_age_ns = int(params.target_max_source_age_s * 1e9)
        self._seq = -1
        self._publish_ns = -1
        self.counts: Counter[str] = Counter()

    def check(self, target: RobotTarget, now_ns: int) -> str | None:
        """None if ``target``, arriving at ``now_ns`` [epoch ns], may be used;
        else why it is dropped."""
        if now_ns - target.publish_ts_ns > self._max_age_ns:
            reason = "stale"
        elif (
            target.engaged
            and target.source_ts_ns
            and now_ns - target.source_ts_ns > self._max_source_age_ns
        ):
            reason = "stale_source"
        elif target.seq <= self._seq and target.publish_ts_ns <= self._publish_ns:
            reason = "out_of_order"
        else:
            self._seq, self._publish_ns = target.seq, target.publish_ts_ns
            return None
        self.counts[reason] += 1
        return reason

    def counters(self) -> dict[str, int]:
        """For ServiceStats: ``targets_dropped_<reason>``."""
        return {f"targets_dropped_{r}": self.counts[r] for r in self.REASONS}
