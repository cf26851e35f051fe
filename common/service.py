"""Lifecycle of one service process: logging, Zenoh session, liveliness, stats, clean shutdown.

Usage, in a service's thin Zenoh adapter::

    with ServiceContext("kinematics", zconf, session_id) as ctx:
        node = KinematicsNode(ctx)       # declares its subscribers and publishers on ctx.bus
        ctx.run_until_stopped()          # returns on SIGINT/SIGTERM (or ctx.stop())
"""

from __future__ import annotations

import gc
import logging
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from enum import IntEnum
from pathlib import Path

import zenoh

from common.bus import BUS_COUNTERS, Bus
from common.counters import Counters
from common.impair import Impairment, control_key
from common.percentiles import PercentileWindow
from common.rate import REALTIME_HELPER_PRIORITY, RateLoop, request_realtime, request_realtime_io
from schemas.keys import SessionKeys
from schemas.messages import CounterKind, ServiceStats, TimingHistogram

STATS_PERIOD_S = 1.0
#: Set by the launcher (teleop.stack): a directory that outlives a service's process for one run
#: of the stack, so that a restarted process finds what its predecessor learnt (calibrations).
STATE_DIR_ENV = "TELEOP_STATE_DIR"


def setup_logging(service: str, level: str | None = None) -> None:
    level = level or os.environ.get("TELEOP_LOG_LEVEL", "INFO")
    logging.basicConfig(
        level=level.upper(),
        format=f"%(asctime)s {service:>10} %(levelname)-7s %(message)s",
        datefmt="%H:%M:%S",
    )


def set_on_signals(event: threading.Event, name: str) -> None:
    """Set ``event`` on SIGINT or SIGTERM (call from the main thread).

    A handler runs on the main thread between two bytecodes, possibly while that thread holds the
    event's lock inside ``wait()``: setting the event from the handler can deadlock (seen: an emg
    service that SIGTERM never stopped). ``SimpleQueue.put`` is reentrant; a thread sets the event.
    """
    signalled: queue.SimpleQueue = queue.SimpleQueue()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: signalled.put(None))

    def set_when_signalled() -> None:
        signalled.get()
        event.set()

    threading.Thread(target=set_when_signalled, name=f"{name}-signals", daemon=True).start()


class ServiceContext:
    """Everything a service needs around its pure logic."""

    def __init__(
        self,
        name: str,
        zconf: zenoh.Config,
        session: str,
        install_signals: bool = True,
        realtime_io: bool = False,
    ):
        """``realtime_io``: a service on the real-time path, whose zenoh threads run under
        SCHED_FIFO (``common.rate.request_realtime_io``, from the thread that opens the session)."""
        self.name = name
        self._realtime_io = realtime_io
        self.keys = SessionKeys(session)
        self.log = logging.getLogger(name)
        self.stop_event = threading.Event()
        self._install_signals = install_signals
        self._loops: dict[str, RateLoop] = {}
        self._counters: list[Callable[[], dict[str, int]]] = []
        self._declared = BUS_COUNTERS
        self._kinds: dict[str, CounterKind] = {}  # of every counter published so far
        self._status: Callable[[], IntEnum] | None = None
        self._timings: dict[str, PercentileWindow] = {}
        self._zconf = zconf
        self._threads: list[threading.Thread] = []
        self._realtime = False  # a real-time loop runs here: the other threads run as its helpers

    def __enter__(self) -> ServiceContext:
        setup_logging(self.name)
        impairment = Impairment.from_env()  # TELEOP_IMPAIR; a bad spec fails before connecting
        if self._realtime_io:
            request_realtime_io()
        if self._install_signals and threading.current_thread() is threading.main_thread():
            set_on_signals(self.stop_event, self.name)
        self.session = zenoh.open(self._zconf)
        self.bus = Bus(self.session, self.name, impairment=impairment)
        if impairment is not None and impairment.control:  # benchmarks change it while we run
            self.bus.impaired_link.follow(self.session, control_key(self.keys.session))
        self._token = None
        self._stats_pub = self.bus.publisher(self.keys.stats(self.name))
        self._stats_seq = 0
        self.spawn("stats", self._publish_stats)
        self.log.info("started (session %s, zenoh id %s)", self.keys.session, self.session.zid())
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
        for t in self._threads:
            t.join(timeout=2.0)
        try:
            if self._token is not None:
                self._token.undeclare()
            self.bus.close()
            self.session.close()
        except Exception:  # closing a session whose router vanished must not mask the real error
            self.log.debug("error while closing the zenoh session", exc_info=True)
        self.log.info("stopped")

    # -- for the service ---------------------------------------------------------------------
    def stop(self) -> None:
        self.stop_event.set()

    @property
    def running(self) -> bool:
        return not self.stop_event.is_set()

    def ready(self) -> None:
        """Declare the liveliness token ``alive/<name>``: subscribers and publishers are in place.

        Supervisors (``teleop up``, ``--wait-for``) treat the token as "ready", so it is declared
        only once the node is set up, never before its subscriptions exist.
        """
        if self._token is None:
            self._token = self.session.liveliness().declare_token(self.keys.alive(self.name))

    def run_until_stopped(self, poll_s: float = 0.1) -> None:
        """Declare readiness, then block until SIGINT/SIGTERM or ``stop()``.

        The objects made while setting up (modules, models) are frozen out of the garbage
        collector's reach: a full collection then walks only what the service makes while it
        runs, so it cannot stall a loop for milliseconds.
        """
        gc.freeze()
        self.ready()
        while not self.stop_event.wait(poll_s):
            pass

    def wait_for_services(self, names: list[str], poll_s: float = 0.5) -> bool:
        """Block until every named service of this session is alive (liveliness);
        False if stopped first."""
        missing = set(names)
        while missing and self.running:
            for name in list(missing):
                if list(self.session.liveliness().get(self.keys.alive(name), timeout=poll_s)):
                    missing.discard(name)
            if missing:
                self.log.info("waiting for %s", ", ".join(sorted(missing)))
                self.stop_event.wait(poll_s)
        return not missing

    def _state_path(self, name: str) -> Path | None:
        root = os.environ.get(STATE_DIR_ENV)
        return Path(root) / self.keys.session / self.name / name if root else None

    def load_state(self, name: str) -> str | None:
        """What a previous process of this service saved under ``name`` in this run, or None."""
        path = self._state_path(name)
        try:
            return path.read_text() if path is not None else None
        except FileNotFoundError:
            return None

    def save_state(self, name: str, text: str) -> None:
        """Keep ``text`` for a restarted process of this run
        (atomic; nothing without a launcher)."""
        path = self._state_path(name)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, path)  # a kill -9 mid-write leaves the old file, never half a new one

    def spawn(self, name: str, target: Callable[[], None]) -> threading.Thread:
        """Start a daemon thread; an exception in it stops the whole service, loudly."""

        def guarded() -> None:
            try:
                if self._realtime:
                    request_realtime(REALTIME_HELPER_PRIORITY)
                target()
            except Exception:
                self.log.exception("thread %s failed; stopping", name)
                self.stop()

        t = threading.Thread(target=guarded, name=f"{self.name}-{name}", daemon=True)
        self._threads.append(t)
        t.start()
        return t

    def rate_loop(
        self, name: str, rate_hz: float, realtime: bool = False, phase_s: float | None = None
    ) -> RateLoop:
        """A RateLoop whose statistics are published in this service's ServiceStats (``phase_s``:
        see :class:`~common.rate.RateLoop`).

        ``realtime``: run the loop's thread under SCHED_FIFO where permitted (1 kHz loops); the
        threads spawned from then on, and the stats thread, run under SCHED_FIFO below it
        (``REALTIME_HELPER_PRIORITY``), so none of them is preempted by other processes while it
        holds the GIL the loop needs.
        """
        self._realtime = self._realtime or realtime
        loop = RateLoop(rate_hz, realtime=realtime, phase_s=phase_s)
        self._loops[name] = loop
        return loop

    def add_counters(self, fn: Callable[[], dict[str, int]], declared: Counters) -> None:
        """Report ``fn()``'s counters every second, of the kinds ``declared`` says
        (common.counters)."""
        self._counters.append(fn)
        self._declared = self._declared + declared

    def report_status(self, fn: Callable[[], IntEnum]) -> None:
        """Report ``fn()`` (a member of this service's enum in schemas.status) every second."""
        self._status = fn

    def add_timing(self, name: str, window: PercentileWindow) -> None:
        """Report the values added to ``window`` each second as timing ``name`` [µs] (its
        percentiles in ``timings_us``, its histogram in ``histograms_us``)."""
        self._timings[name] = window

    # -- internal -----------------------------------------------------------------------------
    def _counter_kinds(self, counters: dict[str, int]) -> dict[str, CounterKind]:
        """The declared kind of each counter that is not a plain count
        (a warning for an undeclared one)."""
        for name in counters.keys() - self._kinds.keys():
            kind = self._declared.kind(name)
            if kind is None:
                self.log.warning(
                    "counter %s is not declared (common.counters): reported as a count", name
                )
            self._kinds[name] = kind or CounterKind.COUNT
        return {
            name: kind for name in counters if (kind := self._kinds[name]) is not CounterKind.COUNT
        }

    def _publish_stats(self) -> None:
        helper = False  # started before the node declared its loops
        while not self.stop_event.wait(STATS_PERIOD_S):
            if self._realtime and not helper:
                helper = True
                request_realtime(REALTIME_HELPER_PRIORITY)
            self.bus.flush_log()
            counters = self.bus.counters()
            for fn in self._counters:
                counters.update(fn())
            timings: dict[str, dict[str, float]] = {}
            histograms: dict[str, TimingHistogram] = {}
            for name, window in self._timings.items():
                timings[name], histogram = window.take()
                if histogram is not None:
                    histograms[name] = histogram
            now = time.time_ns()
            self._stats_pub.put(
                ServiceStats(
                    session=self.keys.session,
                    seq=self._stats_seq,
                    source_ts_ns=now,
                    service=self.name,
                    status=self._status().name if self._status is not None else "",
                    counters=counters,
                    counter_kinds=self._counter_kinds(counters),
                    loops={name: loop.stats() for name, loop in self._loops.items()},
                    timings_us=timings,
                    histograms_us=histograms,
                )
            )
            self._stats_seq += 1
