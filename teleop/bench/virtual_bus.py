"""The bus between the services in virtual time, for benches that step their logic together.

Every message sent arrives ``hop_ns`` later, in the order sent (zenoh on loopback: well under a
millisecond). Each 1 kHz tick (:meth:`VirtualBus.tick`) the robot reports its state at 100 Hz,
what is due is delivered to the sync (increments, grip decisions, robot states) or the robot (the
newest target), the sync checks its queue every 4th tick (250 Hz) and its control loop puts a
target on the bus, as the processes of ``teleop up`` do over zenoh.
"""

from __future__ import annotations

from collections import deque

from schemas.messages import RobotTarget
from services.robot import RobotCore, goal_from_target
from services.sync import Synchroniser

CHECK_EVERY_TICKS = 4  # 250 Hz
STATE_EVERY_TICKS = 10  # 100 Hz


class VirtualBus:
    """Messages in flight between the devices, the sync and the robot (see the module doc)."""

    def __init__(self, sync: Synchroniser, robot: RobotCore, session: str, hop_ms: float = 1.0):
        self.sync, self.robot, self.session = sync, robot, session
        self.hop_ns = int(hop_ms * 1e6)
        self._in_flight: deque[tuple[int, str, object]] = (
            deque()
        )  # (delivery ns, kind, message), FIFO

    def send(self, t_ns: int, kind: str, msg) -> None:
        """``kind``: increment, grip (to the sync), state (robot -> sync) or target
        (sync -> robot)."""
        self._in_flight.append((t_ns + self.hop_ns, kind, msg))

    def tick(self, tick: int, t_ns: int):
        """One 1 kHz tick of the sync's side at ``t_ns``; returns the sync's target (or None)."""
        sync, robot = self.sync, self.robot
        if tick % STATE_EVERY_TICKS == 0:
            self.send(t_ns, "state", robot.snapshot(t_ns).message(self.session, 0))
        goal = None
        while self._in_flight and self._in_flight[0][0] <= t_ns:
            _, kind, msg = self._in_flight.popleft()
            if kind == "increment":
                sync.push_increment(msg, t_ns)
            elif kind == "grip":
                sync.set_grip(msg, t_ns)
            elif kind == "state":
                sync.set_robot_state(msg)
            else:
                goal = msg
        if goal is not None:
            robot.accept(goal_from_target(goal, t_ns / 1e9, robot.params.max_target_distance_m))
        if tick % CHECK_EVERY_TICKS == 0:
            sync.check()
        target = sync.control(t_ns)
        if target is not None:
            self.send(
                t_ns,
                "target",
                RobotTarget(
                    session=self.session,
                    seq=tick,
                    source_ts_ns=target.source_ts_ns,
                    position_m=target.position_m,
                    quaternion=target.quaternion,
                    gripper_closed=target.gripper_closed,
                    engaged=target.engaged,
                ),
            )
        return target
