"""Command-line options the benches and ``teleop up`` share: seed lists and the sensor profile."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sim.profile import PROFILES, SensorProfile, resolve_profile

ProfileOpt = Annotated[
    str, typer.Option(help=f"Sensor profile of the virtual operator: {', '.join(PROFILES)}.")
]
SensorProfileFileOpt = Annotated[
    Path | None,
    typer.Option(
        "--sensor-profile",
        help="Sensor profile file (YAML or JSON of sim.profile.SensorProfile fields, optional "
        "base: NAME); wins over --profile.",
    ),
]


def check_profile(profile: str, file: Path | None) -> SensorProfile:
    """The profile the options name; BadParameter (naming the bad field) otherwise."""
    try:
        return resolve_profile(profile, file)
    except ValueError as exc:
        raise typer.BadParameter(
            str(exc), param_hint="--sensor-profile" if file else "--profile"
        ) from exc


def parse_seeds(text: str) -> list[int]:
    """The seeds ``text`` names (``7``, ``0-9``, ``0,3,100-102``), in order, without repeats;
    BadParameter for anything else."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            first, last = int(lo), int(hi) if hi else int(lo)
            if first < 0 or last < first:
                raise ValueError(part)
            seeds += [s for s in range(first, last + 1) if s not in seeds]
    except ValueError:
        raise typer.BadParameter(
            f"expected seeds like 3, 0-9 or 0,5,100-102, got {text!r}", param_hint="--seeds"
        ) from None
    return seeds
