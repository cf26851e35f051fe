"""``teleop clutch-key``: a keyboard key or a USB foot pedal (which is a keyboard) as the clutch.

Each press of ``--key`` toggles the clutch: ENGAGE when the robot does not follow, DISENGAGE when
it does (the robot's ``engaged`` on ``robot/state`` says which), issuer ``pedal``, shown in the
viewer's health log. It reads the terminal it runs in, so the terminal must have the focus (a
pedal types into the focused window); ``q`` quits. Optional: the gesture clutch
(``--clutch double-squeeze`` on the ingest) and ``teleop engage`` work beside it.
"""

from __future__ import annotations

import select
import sys
import termios
import threading
import time
import tty
from typing import Annotated

import typer
import zenoh
from rich.console import Console

from common.bus import Bus
from common.cli import DEFAULT, SessionOpt
from common.zenoh_args import zenoh_command
from schemas.keys import SessionKeys
from schemas.messages import Command, CommandKind, RobotState

ISSUER = "pedal"
#: Names for keys a pedal commonly sends.
KEY_NAMES = {"space": " ", "enter": "\r", "tab": "\t"}


def toggled(engaged: bool | None) -> CommandKind:
    """What a press asks for, given whether the robot follows (None: not heard yet: engage)."""
    return CommandKind.DISENGAGE if engaged else CommandKind.ENGAGE


@zenoh_command
def clutch_key(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    key: Annotated[
        str,
        typer.Option(
            help="The clutch key: one character, or space, enter, tab (what the pedal sends)."
        ),
    ] = "space",
) -> None:
    """Toggle the clutch with a key or a USB foot pedal
    (the terminal must have the focus; q quits)."""
    char = KEY_NAMES.get(key.lower(), key)
    if len(char) != 1 or char == "q":
        raise typer.BadParameter("one character (not q), or space, enter, tab", param_hint="--key")
    if not sys.stdin.isatty():
        raise typer.BadParameter(
            "reads key presses from a terminal: run it in one", param_hint="--key"
        )
    console = Console(stderr=True)
    keys = SessionKeys(session)
    state: dict[str, bool | None] = {"engaged": None}
    lock = threading.Lock()

    def on_state(msg: RobotState, _key: str) -> None:
        with lock:
            state["engaged"] = msg.engaged

    with zenoh.open(zconf) as zs:
        bus = Bus(zs, "clutch-key")
        bus.subscribe(keys.robot_state, RobotState, on_state)
        publisher = bus.publisher(keys.command, block=True)  # never dropped under congestion
        console.print(f"clutch key {key!r}: press to engage / disengage (q quits)")
        fd = sys.stdin.fileno()
        saved = termios.tcgetattr(fd)
        seq = 0
        try:
            tty.setcbreak(fd)
            while True:
                if not select.select([sys.stdin], [], [], 0.5)[0]:
                    continue
                pressed = sys.stdin.read(1)
                if pressed == "q":
                    break
                if pressed != char:
                    continue
                with lock:
                    kind = toggled(state["engaged"])
                publisher.put(
                    Command(
                        session=session,
                        seq=seq,
                        source_ts_ns=time.time_ns(),
                        kind=kind,
                        issuer=ISSUER,
                    )
                )
                seq += 1
                console.print(f"{kind.value}")
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
