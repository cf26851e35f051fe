"""Network impairment on our own publish path: loss (with bursts), delay, jitter, duplication,
reordering.

A lossy Bluetooth/Wi-Fi hop is emulated where our messages leave a process, so every benchmark
and ``teleop up`` can run the real stack under the same, reproducible conditions. One flag
(``--impair``) or environment variable (``TELEOP_IMPAIR``, read by every service) carries a spec:
comma-separated ``NAME=VALUE`` items, any subset, e.g. ``loss=0.05,delay=20``:

=========  =================================================================================
loss=P     probability that a put starts a loss event (P in [0, 1])
burst=MS   length of a loss event [ms]: every put within it is lost too (default 0: one put)
delay=MS   delay added to every put [ms]
jitter=MS  extra delay, uniform in [0, MS], per put [ms]; the order of a key's puts is kept
dup=P      probability that a put is sent twice (same payload, same seq)
reorder=P  probability that a put is held back and sent right after the key's next put
           (or after ``REORDER_MAX_HOLD_MS`` if no next put comes)
seed=N     seed of the random draws (default 0)
keys=A|B   key expressions to impair (default: sensor data and arm increments)
control=1  also take new specs while running, from ``teleop/<session>/impair`` (benchmarks)
=========  =================================================================================

Each key has its own generator seeded by ``(seed, key)`` and makes the same four draws for every
put, so the n-th put of a key gets the same fate in every run; only where a burst ends depends on
the clock. Delayed puts are released by one scheduler thread at their due times.

With ``control=1`` a benchmark can change the impairment of running processes (e.g. a burst in
the middle of a motion, then recovery) by putting a spec as UTF-8 text on
``teleop/<session>/impair`` (an empty payload: no impairment). It applies from the next put, to
the publishers that match both its ``keys`` and those of the start (which publishers can be
impaired at all is decided when they are declared); the random streams keep the start's seed.
The key is outside schemas/keys.py on purpose: the secure deployment's default-deny ACL never
grants it.
"""

from __future__ import annotations

import heapq
import logging
import os
import random
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import zenoh

from common.counters import Counters

log = logging.getLogger(__name__)

ENV_VAR = "TELEOP_IMPAIR"
#: Sensor streams and arm increments: the links that cross the air in the paper's setup.
DEFAULT_KEYS = ("teleop/*/imu/**", "teleop/*/emg/raw", "teleop/*/arm/increment")
#: ImpairedLink.counters(), per key: what the impairment did (link quality) and sends that failed.
IMPAIR_COUNTERS = Counters(
    fault=["impair_send_errors:*"],
    link=["impair_lost:*", "impair_duplicated:*", "impair_reordered:*"],
)
#: Longest time a reordered put waits for the next put of its key [ms].
REORDER_MAX_HOLD_MS = 100.0

_PROBABILITIES = {"loss": "loss", "dup": "dup", "reorder": "reorder"}
_DURATIONS_MS = {"burst": "burst_ms", "delay": "delay_ms", "jitter": "jitter_ms"}
_OTHERS = ("seed", "keys", "control")


def control_key(session: str) -> str:
    """Where a process started with ``control=1`` takes new specs (UTF-8 text) at run time."""
    return f"teleop/{session}/impair"


@dataclass(frozen=True)
class Impairment:
    """What to do to each matching put. Probabilities in [0, 1], durations in milliseconds."""

    loss: float = 0.0
    burst_ms: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    seed: int = 0
    keys: tuple[str, ...] = DEFAULT_KEYS
    control: bool = False  # take new specs at run time from teleop/<session>/impair

    def __post_init__(self) -> None:
        for name, attr in _PROBABILITIES.items():
            value = getattr(self, attr)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"impairment {name} must be a probability in [0, 1], got {value}")
        for name, attr in _DURATIONS_MS.items():
            value = getattr(self, attr)
            if not 0.0 <= value < 3_600_000:
                raise ValueError(
                    f"impairment {name} must be a duration in ms, >= 0 and < 1 h, got {value}"
                )
        if self.burst_ms > 0 and self.loss == 0:
            raise ValueError(
                "impairment burst needs loss > 0 (burst is the length of a loss event)"
            )
        if not self.keys:
            raise ValueError("impairment keys must name at least one key expression")
        for key in self.keys:
            try:
                zenoh.KeyExpr(key)
            except Exception as exc:
                raise ValueError(
                    f"impairment keys: {key!r} is not a key expression ({exc})"
                ) from None

    @classmethod
    def parse(cls, text: str) -> Impairment:
        """``"loss=0.05,delay=20"`` -> Impairment; ValueError naming the bad item otherwise."""
        values: dict = {}
        for item in (part.strip() for part in text.split(",")):
            if not item:
                raise ValueError(f"impairment spec {text!r}: empty item (stray comma?)")
            name, sep, raw = (s.strip() for s in item.partition("="))
            if not sep or not raw:
                raise ValueError(f"impairment item {item!r}: expected NAME=VALUE")
            attr = (
                _PROBABILITIES.get(name)
                or _DURATIONS_MS.get(name)
                or (name if name in _OTHERS else None)
            )
            if attr is None:
                known = ", ".join([*_PROBABILITIES, *_DURATIONS_MS, *_OTHERS])
                raise ValueError(f"unknown impairment {name!r} (known: {known})")
            if attr in values:
                raise ValueError(f"impairment {name!r} given twice")
            values[attr] = _convert(name, raw)
        return cls(**values)

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None) -> Impairment | None:
        """The spec in ``TELEOP_IMPAIR``, or None when it is unset or empty."""
        text = (environ if environ is not None else os.environ).get(ENV_VAR, "").strip()
        return cls.parse(text) if text else None

    def __str__(self) -> str:
        """The canonical spec (only what differs from the defaults): parse(str(x)) == x."""
        names = {
            **{v: k for k, v in _PROBABILITIES.items()},
            **{v: k for k, v in _DURATIONS_MS.items()},
        }
        items = []
        for f in fields(self):
            value = getattr(self, f.name)
            if value == f.default:
                continue
            text = (
                "|".join(value)
                if f.name == "keys"
                else str(int(value))
                if f.name == "control"
                else repr(value)
            )
            items.append(f"{names.get(f.name, f.name)}={text}")
        return ",".join(items)

    def to_env(self) -> dict[str, str]:
        """Environment for a child process (e.g. ``Stack(env=spec.to_env())``)."""
        return {ENV_VAR: str(self)}

    @property
    def delays(self) -> bool:
        return self.delay_ms > 0 or self.jitter_ms > 0 or self.reorder > 0

    def applies_to(self, key: str) -> bool:
        concrete = zenoh.KeyExpr(key)
        return any(zenoh.KeyExpr(pattern).includes(concrete) for pattern in self.keys)


def _convert(name: str, raw: str):
    if name == "keys":
        return tuple(k.strip() for k in raw.split("|") if k.strip())
    if name == "control":
        if raw.lower() not in ("0", "1", "true", "false"):
            raise ValueError(f"impairment control must be 0 or 1, got {raw!r}")
        return raw.lower() in ("1", "true")
    if name == "seed":
        try:
            return int(raw)
        except ValueError:
            raise ValueError(f"impairment seed must be an integer, got {raw!r}") from None
    try:
        value = float(raw)
    except ValueError:
        what = "a probability" if name in _PROBABILITIES else "a number of milliseconds"
        raise ValueError(f"impairment {name} must be {what}, got {raw!r}") from None
    if value != value:  # NaN passes every range check
        raise ValueError(f"impairment {name} must be a number, got {raw!r}")
    return value


class _Params(NamedTuple):
    """The numbers a put needs, in the units it uses, swapped as one object by ``update``."""

    loss: float
    burst_ns: int
    delay_ns: int
    jitter_ns: float
    dup: float
    reorder: float

    @classmethod
    def of(cls, spec: Impairment) -> _Params:
        return cls(
            spec.loss,
            int(spec.burst_ms * 1e6),
            int(spec.delay_ms * 1e6),
            spec.jitter_ms * 1e6,
            spec.dup,
            spec.reorder,
        )


_UNIMPAIRED = _Params.of(Impairment())


class _KeyState:
    """Per-key random stream and timing state."""

    def __init__(self, spec: Impairment, key: str):
        self.rng = random.Random(f"{spec.seed}:{key}")  # str seeds are hashed deterministically
        self.lock = threading.Lock()
        self.burst_until_ns = -1
        self.last_due_ns = 0
        self.held: list[bytes] | None = None  # copies of a reordered put waiting for the next put


class ImpairedLink:
    """Applies one :class:`Impairment` to the sends of a process's matching publishers."""

    def __init__(self, spec: Impairment, clock_ns: Callable[[], int] = time.monotonic_ns):
        self.spec = spec  # the start's: decides which publishers are wrapped
        self.current = spec  # what impairs them now (``update``)
        self._params: dict[str, _Params] = {}  # per wrapped key; replaced whole by ``update``
        self._clock = clock_ns
        self.counts: Counter[str] = Counter()
        self._counts_lock = threading.Lock()
        self._heap: list[tuple[int, int, Callable[[], None]]] = []
        self._cv = threading.Condition()
        self._order = 0
        self._thread: threading.Thread | None = None
        self._closed = False

    def applies_to(self, key: str) -> bool:
        return self.spec.applies_to(key)

    def update(self, spec: Impairment) -> None:
        """Impair the next puts of the wrapped publishers that match ``spec.keys`` as it says,
        leave the others alone (its seed is ignored: see the module doc)."""
        self.current = replace(spec, seed=self.spec.seed, control=self.spec.control)
        self._params = {key: self._params_for(key) for key in self._params}

    def _params_for(self, key: str) -> _Params:
        return _Params.of(self.current) if self.current.applies_to(key) else _UNIMPAIRED

    def follow(self, session: zenoh.Session, key: str) -> zenoh.Subscriber:
        """Take each spec put on ``key`` (UTF-8 text; empty: none) as the new impairment."""

        def on_spec(sample: zenoh.Sample) -> None:
            text = sample.payload.to_bytes().decode("utf-8", errors="replace").strip()
            try:
                spec = Impairment.parse(text) if text else Impairment()
            except ValueError as exc:
                log.warning("ignored impairment update on %s: %s", key, exc)
                return
            self.update(spec)
            log.warning(
                "network impairment now %r on %s", str(self.current), ", ".join(self.current.keys)
            )

        self._control_sub = session.declare_subscriber(
            key, on_spec
        )  # kept: lives as long as the link
        return self._control_sub

    def wrap(self, key: str, send: Callable[[bytes], None]) -> Callable[[bytes], None]:
        """An impaired ``send(payload)`` for ``key``."""
        state = _KeyState(self.spec, key)
        self._params = {**self._params, key: self._params_for(key)}

        def emit(copies: list[bytes], now: int, u_jitter: float, p: _Params) -> None:
            # FIFO per key: jitter never overtakes (only `reorder` reorders).
            due = max(now + p.delay_ns + int(u_jitter * p.jitter_ns), state.last_due_ns)
            state.last_due_ns = due
            if due <= now:
                for payload in copies:
                    send(payload)
            else:
                self._schedule(due, lambda: self._send_all(key, send, copies))

        def release_held(now: int) -> None:
            held, state.held = state.held, None
            if held is not None:
                emit(held, now, 0.0, self._params[key])

        def impaired_send(payload: bytes) -> None:
            with state.lock:
                now = self._clock()
                p = self._params[
                    key
                ]  # one read: an update between two puts applies to the whole put
                # Always the same four draws per put: the
                # n-th put's fate depends on seed and n only.
                u_loss, u_dup, u_reorder, u_jitter = (state.rng.random() for _ in range(4))
                if now < state.burst_until_ns or u_loss < p.loss:
                    if now >= state.burst_until_ns:
                        state.burst_until_ns = now + p.burst_ns
                    self._count("impair_lost", key)
                    return
                copies = [payload, payload] if u_dup < p.dup else [payload]
                if len(copies) == 2:
                    self._count("impair_duplicated", key)
                if state.held is None and u_reorder < p.reorder:
                    state.held = copies
                    self._count("impair_reordered", key)
                    self._schedule(
                        now + p.delay_ns + int(REORDER_MAX_HOLD_MS * 1e6),
                        lambda held=copies: self._release_if_held(state, held, release_held),
                    )
                    return
                emit(copies, now, u_jitter, p)
                release_held(now)

        return impaired_send

    def _release_if_held(
        self, state: _KeyState, held: list[bytes], release: Callable[[int], None]
    ) -> None:
        with state.lock:
            if state.held is held:  # no next put came in time
                release(self._clock())

    def _send_all(self, key: str, send: Callable[[bytes], None], copies: list[bytes]) -> None:
        try:
            for payload in copies:
                send(payload)
        except (
            Exception
        ) as exc:  # publisher undeclared or session closed while the put was in flight
            self._count("impair_send_errors", key)
            log.debug("impaired send on %s failed: %s", key, exc)

    def _count(self, what: str, key: str) -> None:
        with self._counts_lock:
            self.counts[f"{what}:{key}"] += 1

    def counters(self) -> dict[str, int]:
        with self._counts_lock:
            return dict(self.counts)

    # -- scheduler ---------------------------------------------------------------------------------
    def _schedule(self, due_ns: int, fn: Callable[[], None]) -> None:
        with self._cv:
            if self._closed:
                return
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._run, name="impair-scheduler", daemon=True
                )
                self._thread.start()
            self._order += 1
            heapq.heappush(self._heap, (due_ns, self._order, fn))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._heap or self._heap[0][0] > self._clock()):
                    timeout = (self._heap[0][0] - self._clock()) / 1e9 if self._heap else None
                    self._cv.wait(timeout)
                if self._closed:
                    return
                _, _, fn = heapq.heappop(self._heap)
            fn()

    def close(self) -> None:
        """Stop the scheduler; puts still in flight are lost, as on a link that goes down."""
        with self._cv:
            self._closed = True
            self._heap.clear()
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
