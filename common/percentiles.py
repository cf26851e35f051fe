"""Percentiles of a recent window of values, for the ``timings_us`` of ServiceStats, and the
log-spaced histograms (:class:`schemas.messages.TimingHistogram`) that add up over many reports."""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Iterable, Mapping

import numpy as np

from schemas.messages import HISTOGRAM_BIN_RATIO, HISTOGRAM_BINS, TimingHistogram

_LOG_RATIO = math.log(HISTOGRAM_BIN_RATIO)


def log_histogram(values_us: np.ndarray) -> TimingHistogram:
    """Counts of ``values_us`` [µs] in the bins of :data:`HISTOGRAM_BIN_RATIO` (outside
    :data:`HISTOGRAM_BINS`, in the end bins; zero and below in the first)."""
    values = np.asarray(values_us, dtype=float)
    with np.errstate(divide="ignore"):
        bins = np.floor(np.log(np.maximum(values, 0.0)) / _LOG_RATIO)
    bins = np.clip(
        np.nan_to_num(bins, nan=HISTOGRAM_BINS[1], neginf=HISTOGRAM_BINS[0]), *HISTOGRAM_BINS
    )
    index, count = np.unique(bins.astype(np.int64), return_counts=True)
    return TimingHistogram(counts=dict(zip(index.tolist(), count.tolist())))


def merge_histograms(histograms: Iterable[TimingHistogram]) -> dict[int, int]:
    """The bin counts of several histograms added up."""
    total: dict[int, int] = {}
    for h in histograms:
        for i, n in h.counts.items():
            total[i] = total.get(i, 0) + n
    return total


def histogram_percentile(counts: Mapping[int, int], q: float) -> float:
    """The ``q``-th percentile (0-100) [µs] of the values binned in ``counts``: the upper edge of
    the bin that holds it, so never below the values' own percentile (and within one bin's 2 %
    above it); NaN without values."""
    n = sum(counts.values())
    if n == 0:
        return math.nan
    rank = q / 100.0 * n
    seen = 0
    for i in sorted(counts):
        seen += counts[i]
        if seen >= rank:
            return HISTOGRAM_BIN_RATIO ** (i + 1)
    return HISTOGRAM_BIN_RATIO ** (max(counts) + 1)


class PercentileWindow:
    """Keeps the last ``size`` values (thread-safe); ``take()`` reports and clears them."""

    def __init__(self, size: int = 2048):
        self._values: deque[float] = deque(maxlen=size)
        self._lock = threading.Lock()

    def add(self, value: float) -> None:
        with self._lock:
            self._values.append(value)

    def take(self) -> tuple[dict[str, float], TimingHistogram | None]:
        """p50, p99, max and count of the values since the last call, and their histogram; ({},
        None) if there were none."""
        with self._lock:
            values = np.array(self._values, dtype=float)
            self._values.clear()
        if values.size == 0:
            return {}, None
        p50, p99 = np.percentile(values, [50, 99])
        summary = {
            "p50": float(p50),
            "p99": float(p99),
            "max": float(values.max()),
            "n": float(values.size),
        }
        return summary, log_histogram(values)
