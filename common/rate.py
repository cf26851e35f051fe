"""Fixed-rate loops with absolute deadlines and period statistics."""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from common.percentiles import log_histogram
from schemas.messages import LoopStats

log = logging.getLogger(__name__)

#: SCHED_FIFO priority of real-time loops
#: (1-99; below the kernel's own threads at 50+ on PREEMPT_RT).
REALTIME_PRIORITY = 40
#: SCHED_FIFO priority of the other Python threads of a process with a real-time loop (its state,
#: check and stats threads). A thread that holds the GIL while an ordinary process preempts it
#: keeps the loop waiting for the GIL as long (priority inversion): measured here, 1-3 ms loop
#: periods several times a second with those threads at normal priority. Below the loops, so a
#: loop still preempts them.
REALTIME_HELPER_PRIORITY = 20
#: SCHED_FIFO priority that a process on the path from the bands to the robot (router, ingest,
#: kinematics, emg, sync, robot) takes before it opens its zenoh session: zenoh's threads (network
#: I/O, subscriber callbacks) and the service's own threads inherit it, so a sample on its way to
#: the robot does not wait behind ordinary processes (on a loaded host the operator's samples
#: came seconds late at normal priority). Only for steady, light work: FIFO threads of one
#: priority take no turns, so seconds of CPU (the emg service training a model) would hold up
#: the others on that core; such work runs under :func:`normal_priority`.
REALTIME_IO_PRIORITY = 10
#: Set TELEOP_REALTIME=0 to keep every loop at normal priority.
REALTIME_ENV = "TELEOP_REALTIME"
#: GIL switch interval for processes with real-time loops [s]: the default 5 ms would let any other
#: Python thread of the process delay a 1 ms loop by up to 5 ms.
REALTIME_SWITCH_INTERVAL_S = 1e-4


def request_realtime(priority: int = REALTIME_PRIORITY) -> bool:
    """Run the calling thread under SCHED_FIFO (Linux, needs CAP_SYS_NICE); False if not allowed.

    Measured here under load average ~6 on 2 cores: a 1 kHz sleep loop's period jitter p99 falls
    from ~1000 µs (SCHED_OTHER) to ~15 µs.
    """
    if os.environ.get(REALTIME_ENV, "1") == "0" or not hasattr(os, "sched_setscheduler"):
        return False
    sys.setswitchinterval(REALTIME_SWITCH_INTERVAL_S)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        log.warning(
            "real-time scheduling not permitted (%s): the loop runs at normal priority", exc
        )
        return False
    return True


def request_realtime_io() -> bool:
    """Run the calling thread, and the threads it starts from now on (zenoh's too: they inherit
    it), under SCHED_FIFO at ``REALTIME_IO_PRIORITY``; not in a process started with a positive
    nice value (a background run that asked to yield, e.g. tests under ``nice -n 19``), whose
    messages then compete like any other process's. False if not done.
    """
    if os.nice(0) > 0:
        return False
    return request_realtime(REALTIME_IO_PRIORITY)


@contextmanager
def normal_priority() -> Iterator[None]:
    """Run the block on the calling thread under SCHED_OTHER, then restore its policy: for one-off
    heavy work (seconds of training, a model's loading) in a thread of a process on the real-time
    path, which at its FIFO priority would hold up every other FIFO thread of that priority on
    its core meanwhile."""
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    except (AttributeError, OSError):  # no POSIX scheduling here
        policy = None
    if policy is None or policy == os.SCHED_OTHER:
        yield
        return
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    try:
        yield
    finally:
        try:
            os.sched_setscheduler(0, policy, param)
        except (PermissionError, OSError) as exc:
            log.warning(
                "could not restore this thread's real-time "
                "priority (%s): it runs at normal priority",
                exc,
            )


class RateLoop:
    """Sleep to absolute deadlines at ``rate_hz`` and record the actual periods.

    Deadlines advance by one period per tick, so sleep overshoot does not accumulate into drift;
    after a long stall (more than ``max_catch_up`` periods late) the schedule restarts from now
    instead of bursting to catch up. ``stats()`` summarises the periods since the last call and is
    safe to call from another thread.

    ``phase_s``: the deadlines lie on a grid of the host's monotonic clock (``CLOCK_MONOTONIC``,
    the same in every process), at times ≡ phase_s modulo the period, before and after a stall.
    Two loops of one host then keep a fixed offset, e.g. one that consumes what the other
    publishes ticks just after it has arrived. None: the grid starts wherever the loop started.
    """

    def __init__(
        self,
        rate_hz: float,
        history: int = 4096,
        max_catch_up: int = 10,
        realtime: bool = False,
        phase_s: float | None = None,
    ):
        if rate_hz <= 0:
            raise ValueError(f"rate must be positive, got {rate_hz}")
        self.rate_hz = rate_hz
        self.period_ns = int(round(1e9 / rate_hz))
        self._phase_ns = None if phase_s is None else int(round(phase_s * 1e9)) % self.period_ns
        self._max_late_ns = max_catch_up * self.period_ns
        self._periods = np.zeros(history, dtype=np.int64)
        self._n = 0  # ticks since last stats()
        self._overruns = 0
        self._ticks_total = 0
        self._next = self._first_deadline_after(time.perf_counter_ns())
        self._last = None
        self._lock = threading.Lock()
        self._realtime_pending = realtime
        self.realtime = False

    def sleep(self) -> None:
        """Wait for the next deadline, then record the period that ended.

        A real-time loop switches its thread to SCHED_FIFO on the first call (from the loop's own
        thread, which is the one that must be scheduled on time).
        """
        if self._realtime_pending:
            self._realtime_pending = False
            self.realtime = request_realtime()
        now = time.perf_counter_ns()
        remaining = self._next - now
        if remaining > 0:
            time.sleep(remaining / 1e9)
            now = time.perf_counter_ns()
        if now - self._next > self._max_late_ns:
            self._next = self._first_deadline_after(now)
        else:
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

    @property
    def next_deadline_ns(self) -> int:
        """When the next period ends [perf_counter ns, CLOCK_MONOTONIC]."""
        return self._next

    def _first_deadline_after(self, now_ns: int) -> int:
        """One period after ``now_ns`` [perf_counter ns, CLOCK_MONOTONIC],
        or the grid's next point."""
        if self._phase_ns is None:
            return now_ns + self.period_ns
        return now_ns - (now_ns - self._phase_ns) % self.period_ns + self.period_ns

    def stats(self) -> LoopStats:
        """Rate, jitter and overruns of the periods since the previous call."""
        with self._lock:
            n = min(self._n, len(self._periods))
            periods = (
                self._periods[:n].copy() if self._n <= len(self._periods) else self._periods.copy()
            )
            overruns, ticks = self._overruns, self._ticks_total
            self._n = 0
            self._overruns = 0
        if n == 0:
            return LoopStats(
                rate_hz=0.0, period_p50_us=0.0, jitter_p99_us=0.0, overruns=0, ticks=ticks
            )
        jitter_us = np.abs(periods - self.period_ns) / 1e3
        return LoopStats(
            rate_hz=float(1e9 / periods.mean()),
            period_p50_us=float(np.median(periods) / 1e3),
            jitter_p99_us=float(np.percentile(jitter_us, 99)),
            overruns=overruns,
            ticks=ticks,
            jitter_histogram_us=log_histogram(jitter_us),
        )
