"""The operator's clutch: disengaged, engage requested, engaged, or e-stopped."""

from __future__ import annotations

from enum import Enum

from schemas.messages import CommandKind


class ClutchState(Enum):
    DISENGAGED = "disengaged"
    PENDING = "pending"  # ENGAGE received, waiting for a measured robot pose to latch
    ENGAGED = "engaged"
    ESTOPPED = "estopped"  # like DISENGAGED, and ENGAGE is refused until RESET


class Clutch:
    """State machine of ENGAGE / DISENGAGE / ESTOP / RESET (other commands are not ours)."""

    COMMANDS = (CommandKind.ENGAGE, CommandKind.DISENGAGE, CommandKind.ESTOP, CommandKind.RESET)

    def __init__(self) -> None:
        self.state = ClutchState.DISENGAGED

    @property
    def engaged(self) -> bool:
        return self.state is ClutchState.ENGAGED

    def command(self, kind: CommandKind) -> ClutchState:
        """Apply a command; return the state before it (so the caller sees the edge)."""
        before = self.state
        if kind is CommandKind.ESTOP:
            self.state = ClutchState.ESTOPPED
        elif kind is CommandKind.RESET:
            if before is ClutchState.ESTOPPED:
                self.state = ClutchState.DISENGAGED
        elif kind is CommandKind.DISENGAGE:
            if before in (ClutchState.PENDING, ClutchState.ENGAGED):
                self.state = ClutchState.DISENGAGED
        elif kind is CommandKind.ENGAGE:
            if before is ClutchState.DISENGAGED:
                self.state = ClutchState.PENDING
        return before

    def latch(self) -> None:
        """The pending request was served (the robot pose was latched): now engaged."""
        if self.state is not ClutchState.PENDING:
            raise RuntimeError(f"latch in state {self.state.value}")
        self.state = ClutchState.ENGAGED

    def fault(self) -> None:
        """The target became invalid: open the clutch (the operator must ENGAGE again)."""
        if self.state in (ClutchState.PENDING, ClutchState.ENGAGED):
            self.state = ClutchState.DISENGAGED
