"""Bookkeeping of the increment stream: sequence
(gaps, duplicates, reordering) and arrival timing."""

from __future__ import annotations

from collections import Counter, deque
from enum import Enum

#: The kinematics service publishes at the IMU rate [Hz].
NOMINAL_RATE_HZ = 50.0
#: How many accepted seq numbers are remembered to recognise duplicates.
_RECENT = 64


class Verdict(Enum):
    NEXT = "next"  # the expected one (or the first ever)
    GAP = "gap"  # newer than expected: increments were lost in between
    RESTART = (
        "restart"  # prev_seq == -1: the publisher started a new chain (restart, recalibration)
    )
    DUPLICATE = "duplicate"  # seen before: drop
    OUT_OF_ORDER = (
        "out_of_order"  # older than the newest accepted one: drop (its moment has passed)
    )

    @property
    def accepted(self) -> bool:
        return self in (Verdict.NEXT, Verdict.GAP, Verdict.RESTART)


class IncrementStream:
    """Classifies each received increment and counts what happened to the stream.

    Timing is judged on local receive times against the nominal 50 Hz period: an increment is
    *late* if it came more than 1.5 periods after the previous one (the paper's "delayed": the
    target held meanwhile) and *early* if less than half a period after it (bunched).
    """

    def __init__(self, nominal_rate_hz: float = NOMINAL_RATE_HZ):
        period_ns = 1e9 / nominal_rate_hz
        self._late_ns = 1.5 * period_ns
        self._early_ns = 0.5 * period_ns
        self._last_seq: int | None = None
        self._last_recv_ns: int | None = None
        self._recent: deque[int] = deque(maxlen=_RECENT)
        self.counts: Counter[str] = Counter()

    @property
    def last_recv_ns(self) -> int | None:
        """Local receive time of the newest accepted increment [ns]."""
        return self._last_recv_ns

    def classify(self, seq: int, prev_seq: int, recv_ns: int) -> Verdict:
        self.counts["received"] += 1
        if seq in self._recent:
            verdict = Verdict.DUPLICATE
        elif prev_seq == -1 and self._last_seq is not None:
            verdict = Verdict.RESTART
        elif self._last_seq is None or seq == self._last_seq + 1:
            verdict = Verdict.NEXT
        elif seq > self._last_seq:
            verdict = Verdict.GAP
            self.counts["lost"] += seq - self._last_seq - 1
        else:
            verdict = Verdict.OUT_OF_ORDER
        if verdict is not Verdict.NEXT:
            self.counts[verdict.value] += 1
        if not verdict.accepted:
            return verdict
        if verdict is Verdict.RESTART:
            self._recent.clear()
        if self._last_recv_ns is not None:
            gap_ns = recv_ns - self._last_recv_ns
            if gap_ns > self._late_ns:
                self.counts["late"] += 1
            elif gap_ns < self._early_ns:
                self.counts["early"] += 1
        self._last_seq, self._last_recv_ns = seq, recv_ns
        self._recent.append(seq)
        return verdict
