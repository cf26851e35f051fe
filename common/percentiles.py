"""Percentiles of a recent window of values, for the ``timings_us`` of ServiceStats."""

from __future__ import annotations

import threading
from collections import deque

import numpy as np


class PercentileWindow:
    """Keeps the last ``size`` values (thread-safe); ``summary()`` reports and clears them."""

    def __init__(self, size: int = 2048):
        self._values: deque[float] = deque(maxlen=size)
        self._lock = threading.Lock()

    def add(self, value: float) -> None:
        with self._lock:
            self._values.append(value)

    def summary(self) -> dict[str, float]:
        """p50, p99 and max of the values since the last call; empty if there were none."""
        with self._lock:
            values = np.array(self._values, dtype=float)
            self._values.clear()
        if values.size == 0:
            return {}
        p50, p99 = np.percentile(values, [50, 99])
        return {"p50": float(p50), "p99": float(p99), "max": float(values.max()), "n": float(values.size)}
