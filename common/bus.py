"""Typed publish/subscribe over a Zenoh session.

Messages are pydantic models encoded as JSON. Every payload that fails to decode or validate is
counted per key, logged (rate-limited) with the key's name, and dropped: it never reaches the
callback, so bad input cannot reach the robot and cannot crash a service.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Generic, TypeVar

import zenoh
from pydantic import ValidationError

from common.counters import Counters
from common.impair import IMPAIR_COUNTERS, ImpairedLink, Impairment
from schemas.keys import SessionKeys
from schemas.messages import Message
from schemas.topics import subscriptions

M = TypeVar("M", bound=Message)

#: Payloads larger than this are dropped before parsing [bytes]; the largest real message
#: (an EmgModel) is far below it.
MAX_PAYLOAD_BYTES = 8_500_000

log = logging.getLogger(__name__)
#: Bus.counters(): messages received and dropped per key, and the impairment's.
BUS_COUNTERS = Counters(fault=["dropped:*"], count=["received:*"]) + IMPAIR_COUNTERS
#: A dropped payload, logged: service, count on the key, key, reason.
DROP_WARNING = "%s: dropped message #%d on %s: %s"


class Publisher(Generic[M]):
    """Publishes one message type on one key, stamping ``publish_ts_ns``."""

    def __init__(self, session: zenoh.Session, key: str, express: bool = True, block: bool = False):
        self.key = key
        # express: send at once instead of batching; we care about latency, payloads are small.
        # DROP: a stale sample is worth less than a stalled sender. block=True is for rare messages
        # that must arrive (e.g. a model handed to a running service), even if the queue is full.
        congestion = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self._pub = session.declare_publisher(key, congestion_control=congestion, express=express)
        self._send = self._pub.put  # replaced by an impaired send when the Bus has an Impairment
        self.sent = 0

    def put(self, msg: M) -> None:
        msg.publish_ts_ns = time.time_ns()
        self._send(msg.model_dump_json().encode())
        self.sent += 1

    def undeclare(self) -> None:
        self._pub.undeclare()


class Polled(Generic[M]):
    """A subscription that a loop polls instead of a callback that runs per arrival.

    Arrivals wait in a zenoh ring channel of ``capacity`` samples (the oldest is overwritten when
    it is full), so no Python runs per arrival on a zenoh thread and nothing contends for the GIL
    with the loop that polls. ``drain()`` validates and counts each payload like ``subscribe``
    does; drops are logged later, by the stats thread (``Bus.flush_log``): a real-time loop must
    not log.
    """

    def __init__(self, bus: Bus, key: str, model: type[M], capacity: int):
        self.key = key
        self._bus = bus
        self._model = model
        self._sub = bus.session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))

    def drain(self) -> list[M]:
        """The valid messages that arrived since the last call, oldest first."""
        out = []
        while (sample := self._sub.try_recv()) is not None:
            if sample.kind == zenoh.SampleKind.PUT:
                msg = self._bus.decode(
                    self.key, sample.payload.to_bytes(), self._model, log_now=False
                )
                if msg is not None:
                    out.append(msg)
        return out

    def undeclare(self) -> None:
        self._sub.undeclare()


class Bus:
    """A Zenoh session with typed, validating publishers and subscribers.

    With an ``impairment`` (common/impair.py), publishers on matching keys drop, delay,
    duplicate and reorder their puts as it says; without one, puts go straight to zenoh.
    """

    def __init__(
        self, session: zenoh.Session, service: str = "teleop", impairment: Impairment | None = None
    ):
        self.session = session
        self.service = service
        self._impaired = ImpairedLink(impairment) if impairment is not None else None
        if impairment is not None:
            log.warning(
                "%s: network impairment %s on %s", service, impairment, ", ".join(impairment.keys)
            )
        self.received: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._subscribers: list[zenoh.Subscriber | Polled] = []
        self._deferred: list[tuple[str, tuple]] = []  # warnings to log later: format, args

    @property
    def impaired_link(self) -> ImpairedLink | None:
        """The link that impairs matching publishers (None without an impairment)."""
        return self._impaired

    def publisher(self, key: str, block: bool = False) -> Publisher:
        pub = Publisher(self.session, key, block=block)
        if self._impaired is not None and self._impaired.applies_to(key):
            pub._send = self._impaired.wrap(key, pub._send)
        return pub

    def subscribe(
        self, key: str, model: type[M], callback: Callable[[M, str], None]
    ) -> zenoh.Subscriber:
        """Call ``callback(message, key)`` for each valid ``model`` on ``key`` (may be a wildcard).

        The callback runs on a Zenoh thread: keep it short and thread-safe.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            sample_key = str(sample.key_expr)
            if sample.kind != zenoh.SampleKind.PUT:
                return
            msg = self.decode(sample_key, sample.payload.to_bytes(), model)
            if msg is None:
                return
            try:
                callback(msg, sample_key)
            except Exception:  # a bug in one handler must not kill the session thread
                log.exception("%s: handler for %s failed", self.service, sample_key)
                self._count_drop(sample_key, "handler error")

        sub = self.session.declare_subscriber(key, on_sample)
        self._subscribers.append(sub)
        return sub

    def subscribe_registered(
        self, keys: SessionKeys, name: str, handlers: dict[str, Callable[[Message, str], None]]
    ) -> None:
        """Subscribe to every topic the registry (``schemas.topics``) lists ``name`` as a subscriber
        of, each with its model and ``handlers[topic key]``. ValueError when the handlers and the
        registry disagree, so neither can drift from the other."""
        registered = {t.key: t for t in subscriptions(name)}
        if set(handlers) != set(registered):
            raise ValueError(
                f"{name}: handlers for {sorted(handlers)}, but schemas/topics.py lists "
                f"{sorted(registered)}"
            )
        for key, handler in handlers.items():
            self.subscribe(keys.key(key), registered[key].model, handler)

    def polled(self, key: str, model: type[M], capacity: int = 16) -> Polled[M]:
        """A subscription to ``model`` on ``key`` that a loop polls (see :class:`Polled`)."""
        polled = Polled(self, key, model, capacity)
        self._subscribers.append(polled)
        return polled

    def decode(self, key: str, payload: bytes, model: type[M], log_now: bool = True) -> M | None:
        """Validate one payload; count and drop (return None) anything that is not a ``model``.

        ``log_now`` False: a drop is logged by the next :meth:`flush_log` (from a real-time loop).
        """
        with self._lock:
            self.received[key] += 1
        if len(payload) > MAX_PAYLOAD_BYTES:
            self._count_drop(key, f"oversized payload ({len(payload)} bytes)", log_now)
            return None
        try:
            # strict: no coercion of "1" to 1 or true to 1.0 —
            # a sender with such bugs must be noticed.
            return model.model_validate_json(payload, strict=True)
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first.get("loc", ())) or "payload"
            self._count_drop(key, f"invalid {model.__name__}: {where}: {first.get('msg')}", log_now)
        return None

    def _count_drop(self, key: str, reason: str, log_now: bool = True) -> None:
        with self._lock:
            self.dropped[key] += 1
            n = self.dropped[key]
            # First few in full, then every 100th, so a flood of garbage cannot flood the log.
            if not (n <= 5 or n % 100 == 0):
                return
            if not log_now:
                self._deferred.append((DROP_WARNING, (self.service, n, key, reason)))
                return
        log.warning(DROP_WARNING, self.service, n, key, reason)

    def warn_later(self, fmt: str, *args) -> None:
        """A warning for the next :meth:`flush_log` (the stats thread logs it): a real-time loop
        must not log."""
        with self._lock:
            self._deferred.append((fmt, args))

    def flush_log(self) -> None:
        """Log the warnings deferred by :meth:`warn_later`
        and by drops counted with ``log_now`` False."""
        with self._lock:
            deferred, self._deferred = self._deferred, []
        for fmt, args in deferred:
            log.warning(fmt, *args)

    def counters(self) -> dict[str, int]:
        """Received and dropped counts per key, flat, for ServiceStats."""
        with self._lock:
            out = {f"received:{k}": v for k, v in self.received.items()}
            out.update({f"dropped:{k}": v for k, v in self.dropped.items()})
        if self._impaired is not None:
            out.update(self._impaired.counters())
        return out

    def close(self) -> None:
        for sub in self._subscribers:
            try:
                sub.undeclare()
            except Exception:
                pass
        self._subscribers.clear()
        if self._impaired is not None:
            self._impaired.close()
