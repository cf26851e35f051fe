"""Re-zero (Command REZERO): remove the bands' accumulated heading drift during a session.

What is observable. Without a magnetometer nothing in the bands' data fixes their heading: a
common heading drift of both bands looks exactly like the operator turning on the spot (the
relative drift of the two is observable in principle, through the elbow's hinge, but not the
common part). So a re-zero needs the operator in a known pose: the reference pose, arm straight
forward (the pose the calibration defines as Σ_S x).

What it does. While the operator holds that pose for ``duration_s``, increments keep flowing
with the old alignment (the robot follows as before). Then each band's limb direction in Σ_S,
under the current alignment, is compared with straight forward: its heading error δ_b is removed
from F_b (``BandAlignment.with_heading_correction``), nothing else (mount, tilt) changes. The next
increment starts a new chain (``prev_seq = -1``), so the sync service re-references the target
where it is: the change of heading shows up neither as an increment nor as a jump of the robot.

Refused (logged, alignment unchanged) when the operator evidently was not in the pose: samples
spread more than ``MAX_STILL_SPREAD_DEG``, a segment more than ``MAX_ELEVATION_DEG`` from level,
or a heading error above ``MAX_REZERO_DEG`` (an hour of drift at 0.5°/min is 30°: more means the
arm did not point forward).
"""

from __future__ import annotations

from dataclasses import dataclass

from common.quaternion import from_rotation
from services.kinematics.alignment import ArmAlignment, elevation_deg, heading_deg
from services.kinematics.calibration import (
    MAX_ELEVATION_DEG,
    MAX_STILL_SPREAD_DEG,
    PoseWindow,
    mean_and_spread,
)

#: Largest heading correction a re-zero accepts [deg].
MAX_REZERO_DEG = 45.0


@dataclass(frozen=True)
class RezeroResult:
    samples: int
    delta_upper_deg: float  # heading error removed from the upper-arm band
    delta_forearm_deg: float
    elevation_upper_deg: float
    elevation_forearm_deg: float
    spread_deg: float
    refused: str = ""  # why not applied; empty if applied

    @property
    def applied(self) -> bool:
        return not self.refused


class RezeroWindow:
    """Collects the reference-pose window after a REZERO and estimates the heading errors."""

    def __init__(self, duration_s: float = 0.5):
        self._window = PoseWindow(duration_s)
        self.collecting = False

    def start(self) -> None:
        self._window.clear()
        self.collecting = True

    def add(self, ts_ns: int, q_upper, q_forearm) -> bool:
        """Collect one measured pair; True once the window is complete
        (then call :meth:`estimate`)."""
        done = self._window.add(ts_ns, q_upper, q_forearm)
        if done:
            self.collecting = False
        return done

    def estimate(self, alignment: ArmAlignment) -> RezeroResult:
        deltas, elevations, spread = [], [], 0.0
        for quats, band in (
            (self._window.upper, alignment.upper),
            (self._window.forearm, alignment.forearm),
        ):
            mean, band_spread = mean_and_spread(quats)
            direction = band.limb_direction(from_rotation(mean))
            deltas.append(heading_deg(direction))
            elevations.append(elevation_deg(direction))
            spread = max(spread, band_spread)
        refused = ""
        if spread > MAX_STILL_SPREAD_DEG:
            refused = f"the arm moved ({spread:.1f}° > {MAX_STILL_SPREAD_DEG:g}°)"
        elif max(map(abs, elevations)) > MAX_ELEVATION_DEG:
            refused = (
                f"the arm was not level (segments at {elevations[0]:+.0f}° "
                f"and {elevations[1]:+.0f}°; limit {MAX_ELEVATION_DEG:g}°)"
            )
        elif max(map(abs, deltas)) > MAX_REZERO_DEG:
            refused = (
                f"heading errors {deltas[0]:+.0f}° / {deltas[1]:+.0f}° exceed {MAX_REZERO_DEG:g}°: "
                "was the arm straight forward?"
            )
        return RezeroResult(
            len(self._window), deltas[0], deltas[1], elevations[0], elevations[1], spread, refused
        )
