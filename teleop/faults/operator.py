"""The fault bench's operator: a wrist path of short moves between holds, and its timeline.

The wrist traces a square in the frontal y-z plane, one side per move: a minimum-jerk stroke of
``side_m`` in ``move_s``, then a hold of ``hold_s``, over and over. Faults are injected in the
middle of a move (the robot is at speed) and offsets are measured at the end of a hold (the
operator is still, so the robot has caught up if it ever will).

Times here are seconds of the path (0 = the path's start, ``sim.script.PATH_START_S``
after the operator's stream starts); positions are wrist displacements [m] in Σ_S.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.paths import min_jerk
from sim.script import PATH_START_S

#: Corners of the square, as multiples of the side (y left, z up), visited in order.
_CORNERS = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


@dataclass(frozen=True)
class FaultPath:
    """Moves of ``side_m`` in ``move_s`` separated by holds of ``hold_s``;
    first move after ``lead_s``."""

    side_m: float = 0.08
    move_s: float = 1.2
    hold_s: float = 1.8
    lead_s: float = 1.0

    @property
    def period_s(self) -> float:
        return self.move_s + self.hold_s

    def move_start(self, k: int) -> float:
        return self.lead_s + k * self.period_s

    def move_end(self, k: int) -> float:
        return self.move_start(k) + self.move_s

    def hold_end(self, k: int) -> float:
        """End of the hold after move k (= start of move k + 1)."""
        return self.move_start(k + 1)

    def next_move(self, t_s: float) -> int:
        """Index of the first move that starts at or after ``t_s``."""
        return max(0, math.ceil((t_s - self.lead_s) / self.period_s - 1e-9))

    def next_hold(self, t_s: float, lead_s: float = 0.3, room_s: float = 1.0) -> int:
        """Index j of the first hold (the one after move j) that leaves ``room_s`` after
        max(t_s, its start + lead_s): time to re-engage before move j + 1."""
        j = max(0, self.next_move(t_s) - 1)
        while self.hold_end(j) - max(t_s, self.move_end(j) + lead_s) < room_s:
            j += 1
        return j

    def displacement(self, t_s: np.ndarray) -> np.ndarray:
        """(n, 3) wrist displacement [m] at path times ``t_s``."""
        t = np.asarray(t_s, dtype=float)
        k = np.floor((t - self.lead_s) / self.period_s).astype(int)
        into = t - self.lead_s - k * self.period_s
        s = min_jerk(into / self.move_s)
        start = _CORNERS[np.mod(k, 4)]
        end = _CORNERS[np.mod(k + 1, 4)]
        yz = np.where((k >= 0)[:, None], start + s[:, None] * (end - start), 0.0) * self.side_m
        return np.column_stack([np.zeros(len(t)), yz])

    def write_csv(self, path: Path, duration_s: float, rate_hz: float = 100.0) -> Path:
        """The path as the ingest's ``--path`` CSV (t_s,x_m,y_m,z_m), ``duration_s`` long."""
        t = np.arange(0.0, duration_s, 1.0 / rate_hz)
        p = self.displacement(t)
        rows = "".join(f"{ti:.3f},{x:.6f},{y:.6f},{z:.6f}\n" for ti, (x, y, z) in zip(t, p))
        path.write_text("t_s,x_m,y_m,z_m\n" + rows)
        return path


class OperatorClock:
    """Path time as far as the operator has got: the source time of its newest sample.

    Not the wall clock: on a busy machine the operator's process may fall behind its script, and
    a scenario must act on what the operator does, not on what it should be doing by now.
    """

    def __init__(self, stream_start_ns: int, newest_sample_ns: Callable[[], int]):
        self.path_start_ns = stream_start_ns + int(PATH_START_S * 1e9)
        self._newest = newest_sample_ns

    def now_s(self) -> float:
        """Path time of the operator's newest sample [s]."""
        return (self._newest() - self.path_start_ns) / 1e9

    def epoch_ns(self, t_s: float) -> int:
        return self.path_start_ns + int(t_s * 1e9)
