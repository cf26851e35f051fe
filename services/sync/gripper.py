"""The gripper command: the latest grasp decision; open before the first, held when they stop.

A grasp decision stream that stops (the emg service died, the forearm band's link dropped) holds
the gripper as it was, like the robot's own watchdog does for a stale target: releasing would drop
whatever the gripper carries, wherever the arm is (grippers are built the same way: losing power
must not release the load). A stale stream while the arm's increments still arrive is the grasp
path failing, and is counted and reported, so the hold is not silent; both streams stopping
together is the operator gone (the end of a session), which is not.
"""

from __future__ import annotations

#: No GripState for this long (local receive time) makes the decision stream stale [s].
GRIP_TIMEOUT_S = 0.5


class GripperLatch:
    """Latest GripState.closed by local receive time: False before any, the last one once stale."""

    def __init__(self, timeout_s: float = GRIP_TIMEOUT_S):
        self._timeout_ns = int(timeout_s * 1e9)
        self._state: tuple[bool, int] | None = None  # (closed, receive time [ns])
        self._stale_recv_ns: int | None = (
            None  # receive time of the state whose staleness was counted
        )
        self.stale_episodes = 0  # times the stream went stale while the operator was operating

    def update(self, closed: bool, recv_ns: int) -> None:
        # One tuple assignment: the zenoh thread writes, the control loop reads, no lock needed.
        self._state = (bool(closed), recv_ns)

    def closed(self, now_ns: int, operating: bool) -> bool:
        """The gripper command at ``now_ns``; ``operating``: the arm's increments still arrive."""
        state = self._state
        if state is None:
            return False
        if operating and now_ns - state[1] > self._timeout_ns and self._stale_recv_ns != state[1]:
            self._stale_recv_ns = state[1]
            self.stale_episodes += 1
        return state[0]
