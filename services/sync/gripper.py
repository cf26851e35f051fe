"""The gripper command: the latest grasp decision, open when it is missing or stale."""

from __future__ import annotations

#: A GripState older than this (local receive time) no longer holds the gripper closed [s].
GRIP_TIMEOUT_S = 0.5


class GripperLatch:
    """Latest GripState.closed, by local receive time; False before any and once stale."""

    def __init__(self, timeout_s: float = GRIP_TIMEOUT_S):
        self._timeout_ns = int(timeout_s * 1e9)
        self._state: tuple[bool, int] | None = None  # (closed, receive time [ns])

    def update(self, closed: bool, recv_ns: int) -> None:
        # One tuple assignment: the zenoh thread writes, the control loop reads, no lock needed.
        self._state = (bool(closed), recv_ns)

    def closed(self, now_ns: int) -> bool:
        state = self._state
        return state is not None and state[0] and now_ns - state[1] <= self._timeout_ns
