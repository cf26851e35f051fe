"""``teleop estop``, ``reset``, ``engage``, ``disengage``, ``release``:
the operator's commands from a terminal.

Each publishes one :class:`Command` on the session's ``cmd`` key (blocking under congestion, so it
is never dropped), sends it again every ``RESEND_S`` until the stack shows it took effect, and
says so, or exits with code 1 after ``--timeout`` naming what did not happen. Sending again is
safe: every one of these commands is idempotent where it is handled.

- estop: both the sync (clutch latched, ENGAGE refused) and the robot (holds where it is) stop
  until ``reset``; confirmed by the robot's status ESTOP.
- reset: clears a latched e-stop, or recovers an arm that stopped itself (ROBOT_FAULT); the robot
  stays disengaged. Confirmed by a status other than ESTOP and ROBOT_FAULT.
- engage / disengage: close or open the clutch, as the operator's button does. Engage is confirmed
  when the robot follows (``engaged``), which needs the sync and a stream of increments.
- release: opens the gripper, which holds its state when the grasp decisions stop (emg service
  gone); the next decision rules again. Confirmed by the sync's target commanding it open.

A software e-stop over a network is not a safety function: keep the arm's hardware e-stop in reach.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated

import typer
import zenoh
from rich.console import Console

from common.bus import Bus
from common.cli import DEFAULT, SessionOpt
from common.zenoh_args import zenoh_command
from schemas.keys import SessionKeys
from schemas.messages import Command, CommandKind, Message, RobotState, RobotStatus, RobotTarget

#: How often an unconfirmed command is sent again [s].
RESEND_S = 0.25

TimeoutOpt = Annotated[
    float,
    typer.Option(
        help="Give up (exit code 1) if the stack does not confirm the "
        "command within this many seconds."
    ),
]


@dataclass(frozen=True)
class Confirmation:
    """Which message shows that a command took effect, and how to say it."""

    key: Callable[[SessionKeys], str]
    model: type[Message]
    shows: Callable[[Message], bool]
    text: str


_STATE, _TARGET = (lambda k: k.robot_state), (lambda k: k.robot_target)
_HOLDING = (RobotStatus.ESTOP, RobotStatus.ROBOT_FAULT)
CONFIRMS = {
    # a faulted arm (ROBOT_FAULT) holds as under an e-stop, and RESET is what recovers it
    CommandKind.ESTOP: Confirmation(
        _STATE,
        RobotState,
        lambda s: s.status in _HOLDING,
        "the robot's status is ESTOP (or ROBOT_FAULT)",
    ),
    CommandKind.RESET: Confirmation(
        _STATE,
        RobotState,
        lambda s: s.status not in _HOLDING,
        "the robot's status is no longer ESTOP or ROBOT_FAULT",
    ),
    CommandKind.ENGAGE: Confirmation(
        _STATE, RobotState, lambda s: s.engaged, "the robot follows the operator (engaged)"
    ),
    CommandKind.DISENGAGE: Confirmation(
        _STATE, RobotState, lambda s: not s.engaged, "the robot holds (disengaged)"
    ),
    CommandKind.RELEASE: Confirmation(
        _TARGET, RobotTarget, lambda t: not t.gripper_closed, "the sync commands the gripper open"
    ),
}


def confirmed(kind: CommandKind, msg: Message) -> bool:
    """Whether ``msg`` (a message of the kind's :class:`Confirmation`)
    shows that ``kind`` took effect."""
    return CONFIRMS[kind].shows(msg)


def send_until_confirmed(
    zconf: zenoh.Config, session: str, kind: CommandKind, timeout_s: float
) -> float | None:
    """Send ``kind`` until the stack confirms it; the seconds that took (from the start, with the
    session's opening), or None at the timeout."""
    keys = SessionKeys(session)
    done = threading.Event()
    start = time.monotonic()
    confirmation = CONFIRMS[kind]

    def on_message(msg: Message, _key: str) -> None:
        if confirmation.shows(msg):
            done.set()

    with zenoh.open(zconf) as zs:
        bus = Bus(zs, f"teleop-{kind.value}")
        commands = bus.publisher(keys.command, block=True)
        issuer = f"teleop {kind.value} ({socket.gethostname()})"
        bus.subscribe(confirmation.key(keys), confirmation.model, on_message)
        time.sleep(0.3)  # let the subscribers' interest reach this session before the first put
        seq = 0
        while not done.is_set() and time.monotonic() - start < timeout_s:
            commands.put(
                Command(
                    session=session, seq=seq, source_ts_ns=time.time_ns(), kind=kind, issuer=issuer
                )
            )
            seq += 1
            done.wait(RESEND_S)
        bus.close()
    return time.monotonic() - start if done.is_set() else None


def _run(zconf: zenoh.Config, session: str, kind: CommandKind, timeout: float) -> None:
    if timeout <= 0:
        raise typer.BadParameter("must be positive", param_hint="--timeout")
    took = send_until_confirmed(zconf, session, kind, timeout)
    err = Console(stderr=True)
    what = CONFIRMS[kind].text
    if took is None:
        hint = " Use the arm's hardware e-stop." if kind is CommandKind.ESTOP else ""
        source = "sync" if CONFIRMS[kind].model is RobotTarget else "robot"
        err.print(
            f"[red]{kind.value} not confirmed[/red] within {timeout:g} s: "
            f"nothing on session {session!r} showed that {what} (is the "
            f"{source} service running, on this session?).{hint}"
        )
        raise typer.Exit(1)
    err.print(f"{kind.value}: {what} (confirmed after {took:.2f} s)")


def _command(kind: CommandKind, default_timeout_s: float, doc: str):
    """The typer command that sends ``kind`` (the commands differ only in these)."""

    @zenoh_command
    def command(
        zconf: zenoh.Config, session: SessionOpt = DEFAULT, timeout: TimeoutOpt = default_timeout_s
    ) -> None:
        _run(zconf, session, kind, timeout)

    command.__doc__, command.__name__ = doc, kind.value
    return command


estop = _command(
    CommandKind.ESTOP,
    2.0,
    "Emergency stop: the robot holds and ignores ENGAGE "
    "until `teleop reset` (not a safety function).",
)
reset = _command(
    CommandKind.RESET,
    2.0,
    "Clear a latched e-stop; the robot stays disengaged until the next engage.",
)
engage = _command(
    CommandKind.ENGAGE,
    3.0,
    "Close the clutch: the robot follows the operator's arm from where both are now.",
)
disengage = _command(
    CommandKind.DISENGAGE, 2.0, "Open the clutch: the robot holds, the operator moves freely."
)
release = _command(
    CommandKind.RELEASE,
    2.0,
    "Open the gripper (it holds when the grasp decisions "
    "stop); the next grasp decision rules again.",
)
