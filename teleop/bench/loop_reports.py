"""The services' ~1 s loop and timing reports, summarised over the seconds the bench judges, and
the bare reference loops beside the stack
(:mod:`teleop.bench.reference_loop`) they are judged against.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable

import numpy as np

from common.percentiles import histogram_percentile, merge_histograms
from common.service import STATS_PERIOD_S
from schemas.messages import LoopStats, ServiceStats

OVERRUN_FACTOR = 2  # a period longer than 2x nominal is an overrun (RateLoop)


def summarise_timing(reports: list[ServiceStats], name: str) -> dict[str, float]:
    """p50 and p99 [µs] of every value of the timing ``name`` in the ~1 s ``reports`` (their
    histograms added up; the goal is judged on this p99), and beside it the worst and the median
    second's p99: the worst far above the median, one bad second made it.
    Empty if no report has it."""
    timings = [s.timings_us[name] for s in reports if s.timings_us.get(name)]
    if not timings:
        return {}
    counts = merge_histograms(s.histograms_us[name] for s in reports if name in s.histograms_us)
    p99s = [t["p99"] for t in timings]
    return {
        "p50": histogram_percentile(counts, 50),
        "p99": histogram_percentile(counts, 99),
        "p99_worst_second": float(max(p99s)),
        "p99_median_second": float(np.median(p99s)),
    }


def reports_within(
    reports: list[ServiceStats], span_ns: tuple[int, int] | None
) -> list[ServiceStats]:
    """The ~1 s reports whose second lies wholly within ``span_ns`` [epoch ns]
    (none without a span).

    The loops and timings are judged while the robot follows the operator: the seconds before,
    with the services and the operator's process starting (imports, model training: seconds of
    CPU beside the loops), and the teardown after, are no teleoperation."""
    return [r for r in reports if second_within(r.publish_ts_ns, span_ns)]


def second_within(report_ns: int, span_ns: tuple[int, int] | None) -> bool:
    """Whether the second a report published at ``report_ns`` covers
    (the one before it) lies in ``span_ns``."""
    return span_ns is not None and span_ns[0] + int(STATS_PERIOD_S * 1e9) <= report_ns <= span_ns[1]


def with_baseline(
    seconds: list[tuple[int, LoopStats]], selected: Callable[[int], bool]
) -> list[LoopStats]:
    """The reports (time [epoch ns], stats) whose time is ``selected`` (one span of them), preceded
    by the report before the first of them, the baseline
    :func:`summarise_loop` counts ticks from."""
    chosen = [i for i, (t, _) in enumerate(seconds) if selected(t)]
    if not chosen:
        return []
    return [r for _, r in seconds[max(chosen[0] - 1, 0) : chosen[-1] + 1]]


def summarise_loop(reports: list[LoopStats]) -> dict[str, float]:
    """A loop's run from its ~1 s reports, the first one the baseline (``ticks`` counts every tick
    since the loop started): the median rate, the p99 jitter of all their periods (the goal's) and
    the worst second's, the overruns and the ticks of the intervals after it, so that overruns and
    ticks cover the same seconds."""
    reports = [r for r in reports if r.ticks]
    if len(reports) < 2:
        return {}
    counted, ticks = reports[1:], reports[-1].ticks - reports[0].ticks
    overruns = sum(r.overruns for r in counted)
    return {
        "rate_hz": float(np.median([r.rate_hz for r in counted])),
        "jitter_p99_us": histogram_percentile(
            merge_histograms(r.jitter_histogram_us for r in counted), 99
        ),
        "jitter_p99_worst_second_us": float(max(r.jitter_p99_us for r in counted)),
        "overruns": int(overruns),
        "ticks": int(ticks),
        "overrun_percent": float(100.0 * overruns / max(ticks, 1)),
    }


class ReferenceLoop:
    """:mod:`teleop.bench.reference_loop` as a process beside the stack (pinned to ``cpu`` if
    given), for the ``with`` block."""

    def __init__(self, max_duration_s: float, cpu: int | None = None):
        self._args = [str(max_duration_s)] + ([] if cpu is None else [str(cpu)])
        self._seconds: list[tuple[int, LoopStats]] = []  # (end of the second [epoch ns], its stats)

    def __enter__(self) -> ReferenceLoop:
        # A file, not a pipe read at the end: a full pipe (64 KiB, half a minute of lines with
        # their histograms) would block the loop's writes, its ticks with them.
        self._out = tempfile.TemporaryFile(mode="w+")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "teleop.bench.reference_loop", *self._args],
            stdout=self._out,
            text=True,
        )
        return self

    def __exit__(self, *exc) -> None:
        self._proc.send_signal(signal.SIGTERM)
        self._proc.wait(timeout=10)
        self._out.seek(0)
        lines = [json.loads(line) for line in self._out if line.strip()]
        self._out.close()
        self._seconds = [(s.pop("t_ns"), LoopStats.model_validate(s)) for s in lines]

    def seconds(self, span_ns: tuple[int, int] | None) -> list[tuple[int, LoopStats]]:
        """Its reports of the seconds ending in ``span_ns`` (all if None),
        with their end times [epoch ns]."""
        return [(t, stats) for t, stats in self._seconds if _ends_in(t, span_ns)]

    def summary(self, span_ns: tuple[int, int] | None) -> dict[str, float]:
        """Its loop summarised like the services' over the seconds ending in ``span_ns``
        (all if None)."""
        return summarise_loop(with_baseline(self.seconds(None), lambda t: _ends_in(t, span_ns)))


def count_bad_seconds(
    seconds: list[tuple[int, LoopStats]],
    references: list[list[tuple[int, LoopStats]]],
    limit_us: float,
) -> dict[str, int]:
    """How many of a loop's ``seconds`` (report time [epoch ns], stats of the second before it)
    had jitter p99 above ``limit_us``, and how many of those overlap a second of some
    ``references`` loop (same form) above it too: the host's; the same for its overruns (those in
    seconds that overlap one in which some reference loop overran too)."""
    second_ns = int(STATS_PERIOD_S * 1e9)

    def overlaps(t: int, others: list[int]) -> bool:
        return any(t - second_ns < h and h - second_ns < t for h in others)

    host_bad = [t for ref in references for t, r in ref if r.jitter_p99_us > limit_us]
    host_overran = [t for ref in references for t, r in ref if r.overruns]
    bad = [t for t, r in seconds if r.jitter_p99_us > limit_us]
    return {
        "bad_seconds": len(bad),
        "bad_seconds_host": sum(overlaps(t, host_bad) for t in bad),
        "overruns_host": sum(
            r.overruns for t, r in seconds if r.overruns and overlaps(t, host_overran)
        ),
    }


def _ends_in(t_ns: int, span_ns: tuple[int, int] | None) -> bool:
    return span_ns is None or span_ns[0] <= t_ns <= span_ns[1]
