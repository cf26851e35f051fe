"""Turning P(contraction) into the gripper decision.

- ``paper``: eq. (11), closed iff P > 0.5, decided afresh every window.
- ``hysteresis``: close when P rises above ``close_above``, open when it falls below
  ``open_below``, and hold each state for at least ``min_dwell`` decisions. The band between the
  thresholds removes chatter around 0.5; the dwell stops single-window flickers. Neither delays
  the first reaction to a clear squeeze or release.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

DECISIONS = ("paper", "hysteresis", "hysteresis-wide")
#: (close_above, open_below) of the hysteresis rules.
HYSTERESIS_THRESHOLDS = {"hysteresis": (0.6, 0.4), "hysteresis-wide": (0.7, 0.3)}


class Decision(Protocol):
    """A causal decision rule: one probability in, one gripper state out, per window."""

    def reset(self) -> None: ...

    def step(self, probability: float) -> bool: ...


@dataclass
class PaperDecision:
    """Eq. (11): D(X) = 1 iff P(Y=1|X) > 0.5."""

    threshold: float = 0.5

    def reset(self) -> None:
        pass

    def step(self, probability: float) -> bool:
        return probability > self.threshold


@dataclass
class HysteresisDecision:
    """Two thresholds and a minimum dwell (in decisions); starts open."""

    close_above: float = 0.6
    open_below: float = 0.4
    min_dwell: int = 2
    closed: bool = field(default=False, init=False)
    _held: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.open_below <= self.close_above <= 1.0:
            raise ValueError(
                "need 0 <= open_below <= close_above <= "
                f"1, got {self.open_below}, {self.close_above}"
            )
        if self.min_dwell < 1:
            raise ValueError(f"min_dwell must be >= 1 decision, got {self.min_dwell}")
        self._held = self.min_dwell

    def reset(self) -> None:
        self.closed = False
        self._held = self.min_dwell

    def step(self, probability: float) -> bool:
        self._held += 1
        if self._held > self.min_dwell:
            want = (
                probability > self.close_above
                if not self.closed
                else probability >= self.open_below
            )
            if want != self.closed:
                self.closed = want
                self._held = 1
        return self.closed


def make_decision(name: str, decision_period_s: float, min_dwell_s: float = 0.1) -> Decision:
    """A fresh decision rule by name; ``min_dwell_s`` is rounded up to whole decision periods."""
    if name == "paper":
        return PaperDecision()
    if name in HYSTERESIS_THRESHOLDS:
        close_above, open_below = HYSTERESIS_THRESHOLDS[name]
        return HysteresisDecision(
            close_above,
            open_below,
            min_dwell=max(1, int(np.ceil(min_dwell_s / decision_period_s - 1e-9))),
        )
    raise ValueError(f"unknown decision {name!r}: choose one of {', '.join(DECISIONS)}")


def run(decision: Decision, probabilities: np.ndarray) -> np.ndarray:
    """Apply ``decision`` (from reset) to a time-ordered sequence of probabilities."""
    decision.reset()
    return np.fromiter(
        (decision.step(float(p)) for p in probabilities), dtype=bool, count=len(probabilities)
    )
