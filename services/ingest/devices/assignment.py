"""Which band is which: the user's saved assignment (``teleop bands assign`` writes it).

``$XDG_CONFIG_HOME/armband-teleop/bands.json`` (``~/.config/...`` without XDG_CONFIG_HOME): the
upper-arm and forearm bands' addresses, the arm they are worn on and the radio they are reached
through, so ``--source myo`` (and ``teleop up --device myo``) need no addresses.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

FORMAT = "armband-teleop/bands"


def default_path() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "armband-teleop" / "bands.json"


class BandAssignment(BaseModel):
    """The two bands of one user."""

    model_config = ConfigDict(extra="forbid")

    format: Literal["armband-teleop/bands"] = FORMAT
    version: Literal[1] = 1
    upper_address: str = Field(min_length=1, max_length=64, description="the band on the upper arm")
    forearm_address: str = Field(
        min_length=1, max_length=64, description="the band on the forearm (streams EMG)"
    )
    arm: Literal["right", "left"] = "right"
    radio: str = Field(default="bleak", description="bleak, or tcp/HOST:PORT for simulated bands")

    @model_validator(mode="after")
    def _distinct(self) -> BandAssignment:
        if self.upper_address.lower() == self.forearm_address.lower():
            raise ValueError("the upper-arm and forearm bands have the same address")
        return self


def save(assignment: BandAssignment, path: Path | None = None) -> Path:
    path = path or default_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(assignment.model_dump_json(indent=2) + "\n")
    tmp.replace(path)
    return path


def load(path: Path | None = None) -> BandAssignment:
    """The saved assignment; ValueError (saying what to run)
    when there is none or it is malformed."""
    path = path or default_path()
    try:
        return BandAssignment.model_validate_json(path.read_text())
    except FileNotFoundError:
        raise ValueError(
            f"no band assignment at {path}: run `teleop bands assign` (or give --upper-address "
            "and --forearm-address)"
        ) from None
    except ValidationError as exc:
        raise ValueError(f"{path} is not a band assignment: {exc.errors()[0]['msg']}") from None
