"""A person's band calibration on disk, written by ``teleop calibrate``,
read by kinematics ``--calibration``.

Default place: ``$XDG_CONFIG_HOME/armband-teleop/calibration/<person>.json`` (``~/.config/...``
without XDG_CONFIG_HOME). Content, per band: ``frame`` F_b and ``mount`` M_b (w, x, y, z; see
``services.kinematics.alignment``), which are what gets used, and for people the heading offset,
mount roll and tilt in degrees and how well the poses were held.

How long it is valid. The mount (how the band sits on the arm) holds while the band stays on.
The heading offset holds only while the band stays powered: its inertial frame starts anew when
it wakes, and drifts. So calibrate right before a session, start kinematics with the file, and
re-zero (``teleop rezero``) during the session; a saved mount is reused by the CALIBRATE
command (reference pose), which then re-estimates the heading only.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from common.arm_model import ArmSide
from schemas.messages import Finite, Quaternion
from services.kinematics.alignment import ArmAlignment, BandAlignment
from services.kinematics.calibration import TwoPoseBand, TwoPoseResult

FORMAT = "armband-teleop/calibration"
PERSON_PATTERN = r"^[A-Za-z0-9_.-]{1,64}$"


def calibration_dir() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "armband-teleop" / "calibration"


def default_path(person: str) -> Path:
    return calibration_dir() / f"{person}.json"


class BandCalibration(BaseModel):
    model_config = ConfigDict(extra="forbid")

    frame: Quaternion = Field(description="F_b: Σ_I -> Σ_S correction, applied on the left")
    mount: Quaternion = Field(
        description="M_b: the band's axes in its limb's frame; its inverse applied on the right"
    )
    heading_offset_deg: Finite = Field(
        description="heading the band reports for a limb pointing forward"
    )
    mount_roll_deg: Finite = Field(description="band turned about the limb axis")
    mount_tilt_deg: Finite = Field(description="band x axis from the limb axis")
    hang_spread_deg: Finite
    forward_spread_deg: Finite
    forward_elevation_deg: Finite

    @classmethod
    def from_estimate(cls, band: TwoPoseBand) -> BandCalibration:
        a = band.alignment
        return cls(
            frame=tuple(a.frame),
            mount=tuple(a.mount),
            heading_offset_deg=a.heading_offset_deg,
            mount_roll_deg=a.mount_roll_deg,
            mount_tilt_deg=a.mount_tilt_deg,
            hang_spread_deg=band.hang_spread_deg,
            forward_spread_deg=band.forward_spread_deg,
            forward_elevation_deg=band.forward_elevation_deg,
        )

    def alignment(self) -> BandAlignment:
        return BandAlignment(self.frame, self.mount)


class CalibrationFile(BaseModel):
    model_config = ConfigDict(extra="forbid")

    format: Literal["armband-teleop/calibration"] = FORMAT
    version: Literal[1] = 1
    person: str = Field(pattern=PERSON_PATTERN)
    #: A band's mount is how it sits on one arm: the other arm's is another calibration.
    arm: ArmSide = "right"
    created_utc: str
    procedure: Literal["hang+forward"] = "hang+forward"
    upper: BandCalibration
    forearm: BandCalibration

    @classmethod
    def from_result(
        cls, person: str, result: TwoPoseResult, arm: ArmSide = "right"
    ) -> CalibrationFile:
        now = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
        return cls(
            person=person,
            arm=arm,
            created_utc=now,
            upper=BandCalibration.from_estimate(result.upper),
            forearm=BandCalibration.from_estimate(result.forearm),
        )

    def alignment(self, arm: ArmSide | None = None) -> ArmAlignment:
        """The bands' alignment; ValueError if ``arm`` is given and the file is of the other arm."""
        if arm is not None and arm != self.arm:
            raise ValueError(
                f"the calibration of {self.person} is of the {self.arm} arm, the bands are on the "
                f"{arm} arm: run `teleop calibrate --arm {arm}` with the bands where they are now"
            )
        return ArmAlignment(self.upper.alignment(), self.forearm.alignment())


def save(calibration: CalibrationFile, path: Path) -> Path:
    """Write atomically (a crash never leaves half a file); creates the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(calibration.model_dump(mode="json"), indent=2) + "\n")
    tmp.replace(path)
    return path


def load(path: Path) -> CalibrationFile:
    """Read and validate; ValueError naming the file and the first problem."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the calibration: {exc.strerror}") from exc
    try:
        return CalibrationFile.model_validate_json(text)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ())) or "file"
        raise ValueError(
            f"{path}: not a valid calibration file: {where}: {first.get('msg')}"
        ) from exc
