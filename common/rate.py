"""Fixed-rate loops with absolute deadlines and period statistics."""

from __future__ import annotations

import threading
import time

import numpy as np

from schemas.messages import LoopStats


class RateLoop:
    """Sleep to absolute deadlines at ``rate_hz`` and record the actual periods.

    Deadlines advance by one period per tick, so sleep overshoot does not accumulate into drift;
    after a long stall (more than ``max_catch_up`` periods late) the schedule restarts from now
    instead of bursting to catch up. ``stats()`` summarises the periods since the last call and is
    safe to call from another thread.
    """

    def __init__(self, rate_hz: float, history: int = 4096, max_catch_up: int = 10):
        if rate_hz <= 0:
            raise ValueError(f"rate must be positive, got {rate_hz}")
        self.rate_hz = rate_hz
        self.period_ns = int(round(1e9 / rate_hz))
        self._max_late_ns = max_catch_up * self.period_ns
        self._periods = np.zeros(history, dtype=np.int64)
        self._n = 0  # ticks since last stats()
        self._overruns = 0
        self._ticks_total = 0
        self._next = time.perf_counter_ns() + self.period_ns
        self._last = None
        self._lock = threading.Lock()

    def sleep(self) -> None:
        """Wait for the next deadline, then record the period that ended."""
        now = time.perf_counter_ns()
        remaining = self._next - now
        if remaining > 0:
            time.sleep(remaining / 1e9)
            now = time.perf_counter_ns()
        if now - self._next > self._max_late_ns:
            self._next = now
        self._next += self.period_ns
        if self._last is not None:
            period = now - self._last
            with self._lock:
                self._periods[self._n % len(self._periods)] = period
                self._n += 1
                self._ticks_total += 1
                if period > 2 * self.period_ns:
                    self._overruns += 1
        self._last = now

    def stats(self) -> LoopStats:
        """Rate, jitter and overruns of the periods since the previous call."""
        with self._lock:
            n = min(self._n, len(self._periods))
            periods = self._periods[:n].copy() if self._n <= len(self._periods) else self._periods.copy()
            overruns, ticks = self._overruns, self._ticks_total
            self._n = 0
            self._overruns = 0
        if n == 0:
            return LoopStats(rate_hz=0.0, period_p50_us=0.0, jitter_p99_us=0.0, overruns=0, ticks=ticks)
        return LoopStats(
            rate_hz=float(1e9 / periods.mean()),
            period_p50_us=float(np.median(periods) / 1e3),
            jitter_p99_us=float(np.percentile(np.abs(periods - self.period_ns), 99) / 1e3),
            overruns=overruns,
            ticks=ticks,
        )
