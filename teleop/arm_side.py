"""``--arm``: the side the bands are worn on, for the tools that start or calibrate a session.

Given, it is checked; not given, it is the saved band assignment's (``teleop bands assign --arm``),
else right. The services take it as given (their ``arm`` parameter).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from common.arm_model import ARM_SIDES

ArmOpt = Annotated[
    str | None,
    typer.Option(
        help="The arm the bands are worn on: right or left (default: the saved band "
        "assignment's, else right)."
    ),
]


def resolve_arm(arm: str | None, bands: Path | None = None) -> str:
    """``arm`` checked, else the arm of the assignment in ``bands`` (default: the user's), else
    right; typer.BadParameter for anything but right or left."""
    if arm is None:
        from services.ingest import assignment  # a Bluetooth stack: only when needed

        try:
            return assignment.load(bands).arm
        except ValueError:  # none saved (bands not assigned yet, or not Myos): the default
            return "right"
    if arm not in ARM_SIDES:
        raise typer.BadParameter("right or left", param_hint="--arm")
    return arm
