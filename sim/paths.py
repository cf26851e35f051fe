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

Shapes are designed in the frontal y-z plane, 0.30 m across (square side, triangle side, circle
diameter, pentagram width), with their bounding box centred on the start pose's y and their bottom
at its z; each starts at its lower-left corner (circle: its bottom point) as seen by the operator.

Nobody draws in the air on a plane, though: with nothing to press against, the hand moves on a
surface curved towards the body (the arm swings about the shoulder and elbow) and wanders slowly
in depth. :class:`FreehandPath` adds both to a planar shape, as x (depth) motion:

- curvature: the hand sweeps a sphere of radius ``DRAWING_RADIUS_M`` = 0.5 m centred behind the
  shape's centre (about where the shoulder is: the arm swings about it, the elbow opening a
  little); a corner of the square, 0.21 m from its centre, lies 47 mm nearer the body;
- depth wander: a sum of three sinusoids of random frequency in 0.2-0.8 Hz and random phase,
  ``DEPTH_WANDER_RMS_M`` = 15 mm RMS, fading in and out over the first and last second of the path.
  Mid-air drawing without a surface deviates from the intended plane by one to two centimetres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from common.csv_table import CsvFormatError, read_time_table

SHAPES = ("square", "triangle", "circle", "pentagram")
SHAPE_SIZE_M = 0.30
#: Mean wrist speed along a shape [m/s] (people trace such shapes at about 0.1-0.15 m/s).
SHAPE_SPEED_M_S = 0.12
#: Fraction of a stroke's duration during which the next one has already begun.
STROKE_OVERLAP = 0.15
#: Circle speed ramps at start and end [s].
CIRCLE_RAMP_S = 1.0
#: Radius of the surface the hand sweeps when drawing in the air [m] (see the module doc).
DRAWING_RADIUS_M = 0.5
#: Slow wander of the hand in depth while drawing: RMS [m], frequency band [Hz], components.
DEPTH_WANDER_RMS_M = 0.015
DEPTH_WANDER_BAND_HZ = (0.2, 0.8)
DEPTH_WANDER_COMPONENTS = 3
#: The wander fades in over this long after the path starts, and out before it ends [s].
DEPTH_WANDER_RAMP_S = 1.0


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
    """One turn of a circle in the y-z plane, starting at its bottom point, counter-clockwise as
    seen by the operator (first towards -y, i.e. to the operator's right)."""

    radius_m: float = SHAPE_SIZE_M / 2
    speed_m_s: float = SHAPE_SPEED_M_S
    ramp_s: float = CIRCLE_RAMP_S

    def __post_init__(self) -> None:
        # Each ramp covers half the distance it would at full speed, so the turn takes L/v + ramp.
        object.__setattr__(
            self, "duration_s", 2 * np.pi * self.radius_m / self.speed_m_s + self.ramp_s
        )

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
    """A path given as samples (t_s increasing from 0, displacement (n, 3)),
    linearly interpolated."""

    t_s: np.ndarray
    xyz_m: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration_s", float(self.t_s[-1]))

    def displacement(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        return np.column_stack([np.interp(t, self.t_s, self.xyz_m[:, i]) for i in range(3)])


@dataclass(frozen=True)
class DepthWander:
    """Slow motion towards and away from the body while drawing: x(t) = e(t)·Σ_k a·sin(2π f_k t +
    φ_k), zero outside [0, duration_s]; the envelope e rises and falls by s(τ) over ``ramp_s``."""

    freq_hz: np.ndarray  # (K,)
    phase_rad: np.ndarray  # (K,)
    amplitude_m: float  # of each component
    duration_s: float
    ramp_s: float = DEPTH_WANDER_RAMP_S

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        duration_s: float,
        rms_m: float = DEPTH_WANDER_RMS_M,
        band_hz: tuple[float, float] = DEPTH_WANDER_BAND_HZ,
        components: int = DEPTH_WANDER_COMPONENTS,
    ) -> DepthWander:
        # The RMS of a sum of K unit sinusoids is sqrt(K/2).
        return cls(
            rng.uniform(*band_hz, components),
            rng.uniform(0, 2 * np.pi, components),
            rms_m / np.sqrt(components / 2),
            duration_s,
        )

    def depth_m(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        envelope = min_jerk(t / self.ramp_s) * min_jerk((self.duration_s - t) / self.ramp_s)
        waves = np.sin(2 * np.pi * self.freq_hz[None] * t[:, None] + self.phase_rad[None]).sum(
            axis=1
        )
        return envelope * self.amplitude_m * waves


@dataclass(frozen=True)
class FreehandPath:
    """A planar shape (x = 0) as drawn in the air: bent onto a sphere of ``radius_m`` centred behind
    the shape's centre, plus an optional depth wander (see the module doc). Displacements from the
    start, like every path; the curvature adds nothing at the start or wherever the hand is as far
    from the shape's centre as it started."""

    shape: WristPath
    radius_m: float = DRAWING_RADIUS_M
    wander: DepthWander | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration_s", self.shape.duration_s)
        p = self.shape.displacement(np.linspace(0.0, self.shape.duration_s, 2001))
        object.__setattr__(self, "_centre_yz", (p[:, 1:].max(axis=0) + p[:, 1:].min(axis=0)) / 2)

    def with_wander(self, rng: np.random.Generator) -> FreehandPath:
        return FreehandPath(self.shape, self.radius_m, DepthWander.random(rng, self.duration_s))

    def _sag_m(self, yz: np.ndarray) -> np.ndarray:
        """How much nearer the body the sphere is at these (y, z) than at the shape's centre [m]."""
        rho_sq = np.sum(np.square(yz - self._centre_yz), axis=-1)
        return self.radius_m - np.sqrt(self.radius_m**2 - rho_sq)

    def displacement(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        p = self.shape.displacement(t)
        p[:, 0] += self._sag_m(np.zeros(2)) - self._sag_m(p[:, 1:])
        if self.wander is not None:
            p[:, 0] += self.wander.depth_m(t)
        return p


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
            raise CsvFormatError(
                f"{path}: the displacement at t_s = 0 must be zero (it is relative to the start)"
            )
    else:
        data = np.vstack([np.zeros(4), data])
    return SampledPath(data[:, 0], data[:, 1:])
