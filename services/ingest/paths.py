"""Wrist paths of the virtual operator, with human-like velocity profiles.

Every path is a wrist *displacement* [m] in Σ_S (x forward, y left, z up) from where it starts,
as a function of time [s] from its start: zero at t <= 0, held at its end after ``duration_s``.

- Straight strokes are minimum-jerk submovements (Flash & Hogan 1985): s(τ) = 10τ³ − 15τ⁴ + 6τ⁵,
  bell-shaped speed, zero velocity and acceleration at both ends. A polygon is a sum of strokes
  where each begins before the previous ends (``overlap``, a fraction of a stroke's duration), which
  rounds its corners and keeps the hand moving through them, as people draw.
- A circle is traversed at constant speed between smooth speed ramps (the speed follows s(τ) up
  and down), as the two-thirds power law predicts for constant curvature.
- A recorded or hand-made path (CSV ``t_s,x_m,y_m,z_m``) is interpolated linearly.

Shapes lie in the frontal y-z plane, 0.30 m across (square side, triangle side, circle diameter,
pentagram width), with their bounding box centred on the start pose's y and their bottom at its z;
each starts at its lower-left corner (circle: its bottom point) as seen by the operator.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from services.ingest.csv_table import CsvFormatError, read_time_table

SHAPES = ("square", "triangle", "circle", "pentagram")
SHAPE_SIZE_M = 0.30
#: Mean wrist speed along a shape [m/s] (people trace such shapes at about 0.1-0.15 m/s).
SHAPE_SPEED_M_S = 0.12
#: Fraction of a stroke's duration during which the next one has already begun.
STROKE_OVERLAP = 0.15
#: Circle speed ramps at start and end [s].
CIRCLE_RAMP_S = 1.0


def min_jerk(tau):
    """Minimum-jerk position profile s(τ), τ clipped to [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _min_jerk_integral(tau):
    """∫_0^τ s(u) du for τ in [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**4 * (2.5 - 3.0 * tau + tau**2)


class WristPath(Protocol):
    duration_s: float

    def displacement(self, t_s) -> np.ndarray:
        """(n, 3) displacements [m] at times ``t_s`` (array, s from the path's start)."""


@dataclass(frozen=True)
class StrokePath:
    """Overlapping minimum-jerk strokes through ``vertices`` ((k, 3), displacements, first = 0)."""

    vertices: np.ndarray
    speed_m_s: float = SHAPE_SPEED_M_S
    overlap: float = STROKE_OVERLAP

    def __post_init__(self) -> None:
        steps = np.diff(self.vertices, axis=0)
        lengths = np.linalg.norm(steps, axis=1)
        durations = lengths / self.speed_m_s
        starts = np.concatenate([[0.0], np.cumsum(durations[:-1] * (1.0 - self.overlap))])
        object.__setattr__(self, "_steps", steps)
        object.__setattr__(self, "_durations", durations)
        object.__setattr__(self, "_starts", starts)
        object.__setattr__(self, "duration_s", float(starts[-1] + durations[-1]))

    @property
    def length_m(self) -> float:
        return float(np.sum(np.linalg.norm(self._steps, axis=1)))

    def displacement(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        progress = min_jerk((t[:, None] - self._starts[None, :]) / self._durations[None, :])
        return self.vertices[0] + progress @ self._steps


@dataclass(frozen=True)
class CirclePath:
    """One turn of a circle in the y-z plane, starting at its bottom point, counter-clockwise as seen
    by the operator (first towards -y, i.e. to the operator's right)."""

    radius_m: float = SHAPE_SIZE_M / 2
    speed_m_s: float = SHAPE_SPEED_M_S
    ramp_s: float = CIRCLE_RAMP_S

    def __post_init__(self) -> None:
        # Each ramp covers half the distance it would at full speed, so the turn takes L/v + ramp.
        object.__setattr__(self, "duration_s", 2 * np.pi * self.radius_m / self.speed_m_s + self.ramp_s)

    @property
    def length_m(self) -> float:
        return float(2 * np.pi * self.radius_m)

    def _arc_length(self, t: np.ndarray) -> np.ndarray:
        """Distance travelled [m]: ramp up, cruise, ramp down (speed follows s(τ))."""
        v, r, total = self.speed_m_s, self.ramp_s, self.duration_s
        up = v * r * _min_jerk_integral(t / r)
        cruise = v * (np.clip(t, r, total - r) - r)
        down = v * r * (0.5 - _min_jerk_integral(1.0 - np.clip(t - (total - r), 0.0, r) / r))
        return up + cruise + down

    def displacement(self, t_s) -> np.ndarray:
        t = np.clip(np.atleast_1d(np.asarray(t_s, dtype=float)), 0.0, self.duration_s)
        angle = self._arc_length(t) / self.radius_m
        y = -self.radius_m * np.sin(angle)
        z = self.radius_m * (1.0 - np.cos(angle))
        return np.column_stack([np.zeros_like(t), y, z])


@dataclass(frozen=True)
class SampledPath:
    """A path given as samples (t_s increasing from 0, displacement (n, 3)), linearly interpolated."""

    t_s: np.ndarray
    xyz_m: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration_s", float(self.t_s[-1]))

    def displacement(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        return np.column_stack([np.interp(t, self.t_s, self.xyz_m[:, i]) for i in range(3)])


def _yz(points_yz) -> np.ndarray:
    """(k, 2) points in the y-z plane -> (k, 3) displacements from the first point."""
    p = np.asarray(points_yz, dtype=float)
    p = np.column_stack([np.zeros(len(p)), p])
    return p - p[0]


def _centred(points_yz) -> np.ndarray:
    """Shift (y, z) points so the bounding box is centred on y = 0 with its bottom at z = 0."""
    p = np.asarray(points_yz, dtype=float)
    return p - np.array([(p[:, 0].max() + p[:, 0].min()) / 2, p[:, 1].min()])


def shape_layout(shape: str, size_m: float = SHAPE_SIZE_M) -> np.ndarray:
    """(y, z) of the shape's vertices relative to its box (bottom centre = 0), in drawing order.

    "Left" as seen by the operator is +y. Polygons are closed (last vertex = first).
    """
    s = size_m
    if shape == "square":
        pts = [(s / 2, 0), (-s / 2, 0), (-s / 2, s), (s / 2, s), (s / 2, 0)]
    elif shape == "triangle":
        h = s * np.sqrt(3) / 2
        pts = [(s / 2, 0), (-s / 2, 0), (0, h), (s / 2, 0)]
    elif shape == "pentagram":
        # Star polygon {5/2}: every second vertex of a pentagon whose point is up, width = size.
        radius = s / (2 * np.cos(np.radians(18)))
        angles = np.radians(90 + 72 * np.array([3, 0, 2, 4, 1, 3]))  # from the lower left
        pts = list(zip(radius * np.cos(angles), radius * np.sin(angles)))
    elif shape == "circle":
        pts = [(0, 0), (0, s)]
    else:
        raise ValueError(f"unknown shape {shape!r}; choose from {', '.join(SHAPES)}")
    return _centred(pts)


def shape_path(
    shape: str, size_m: float = SHAPE_SIZE_M, speed_m_s: float = SHAPE_SPEED_M_S
) -> tuple[np.ndarray, WristPath]:
    """The shape's start offset (y-z of its first point from the box's bottom centre, as a 3-vector)
    and its path (displacement from that start)."""
    layout = shape_layout(shape, size_m)
    start = np.array([0.0, *layout[0]])
    if shape == "circle":
        return start, CirclePath(size_m / 2, speed_m_s)
    return start, StrokePath(_yz(layout), speed_m_s)


PATH_HEADER = ["t_s", "x_m", "y_m", "z_m"]


def load_path_csv(path: Path) -> SampledPath:
    """Read a wrist path CSV: header ``t_s,x_m,y_m,z_m``, displacement from the start [s, m].

    Times must increase strictly and start at or after 0; the displacement at t = 0 is zero (the
    path starts where the operator is), interpolated to the first row if that comes later.
    Raises CsvFormatError naming the file and line of the first problem.
    """
    data = read_time_table(path, PATH_HEADER)
    if data[0, 0] < 0:
        raise CsvFormatError(f"{path}: t_s must start at or after 0")
    if data[0, 0] == 0:
        if np.linalg.norm(data[0, 1:]) > 1e-9:
            raise CsvFormatError(f"{path}: the displacement at t_s = 0 must be zero (it is relative to the start)")
    else:
        data = np.vstack([np.zeros(4), data])
    return SampledPath(data[:, 0], data[:, 1:])
