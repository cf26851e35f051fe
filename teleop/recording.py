"""Record every message of a session to MCAP, and replay it with the original timing.

The MCAP file holds one channel per key (topic = the key expression, message encoding ``json``,
schema = the message's JSON Schema), log time = receive time, publish time = the sender's
``publish_ts_ns``. Payloads are stored as received, so a replay puts exactly the same bytes on
the bus: any single service can then be run in isolation on recorded input. Foxglove and the
``mcap`` CLI open these files too.
"""

from __future__ import annotations

import fnmatch
import json
import logging
import queue
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import Writer

from schemas.keys import ROOT, SessionKeys, model_of, split_key

log = logging.getLogger("recording")
PROFILE = "armband-teleop"


class McapRecorder:
    """Subscribes to ``teleop/<session>/**`` and writes each sample from a writer thread."""

    def __init__(self, session: zenoh.Session, keys: SessionKeys, path: Path):
        self.path = path
        self.count = 0
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._file = open(path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile=PROFILE)
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._thread = threading.Thread(target=self._write_loop, name="mcap-writer", daemon=True)
        self._thread.start()
        self._sub = session.declare_subscriber(keys.all, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._queue.put((str(sample.key_expr), time.time_ns(), sample.payload.to_bytes()))

    def _channel(self, key: str) -> int:
        if key not in self._channels:
            model = model_of(key)
            schema_id = 0
            if model is not None:
                if model.__name__ not in self._schemas:
                    self._schemas[model.__name__] = self._writer.register_schema(
                        name=model.__name__, encoding="jsonschema",
                        data=json.dumps(model.model_json_schema()).encode())
                schema_id = self._schemas[model.__name__]
            self._channels[key] = self._writer.register_channel(topic=key, message_encoding="json",
                                                                schema_id=schema_id)
        return self._channels[key]

    def _write_loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            key, log_time, data = item
            self._writer.add_message(self._channel(key), log_time=log_time, data=data,
                                     publish_time=_publish_time(data, log_time), sequence=self.count)
            self.count += 1

    def close(self) -> None:
        self._sub.undeclare()
        self._queue.put(None)
        self._thread.join()
        self._writer.finish()
        self._file.close()


def _publish_time(data: bytes, default: int) -> int:
    """The sender's publish_ts_ns, without validating the whole message."""
    try:
        value = json.loads(data).get("publish_ts_ns")
    except (ValueError, AttributeError):
        return default
    return value if isinstance(value, int) and value > 0 else default


@dataclass(frozen=True)
class RecordedMessage:
    key: str
    log_time_ns: int  # when the recorder received it
    publish_time_ns: int  # when the sender sent it (its publish_ts_ns), else the log time
    data: bytes


def read_recording(path: Path, include: list[str] | None = None,
                   exclude: list[str] | None = None) -> Iterator[RecordedMessage]:
    """Messages of an MCAP recording in log-time order; ValueError on a file that is not one.

    ``include``/``exclude`` are glob patterns on the key's suffix after ``teleop/<session>/``
    (e.g. ``imu/*``).
    """
    try:
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
                _, suffix = split_key(channel.topic)
                if include and not any(fnmatch.fnmatch(suffix, p) for p in include):
                    continue
                if exclude and any(fnmatch.fnmatch(suffix, p) for p in exclude):
                    continue
                yield RecordedMessage(channel.topic, message.log_time, message.publish_time, message.data)
    except (McapError, EOFError, struct.error, ValueError) as exc:  # struct.error: file cut short
        raise ValueError(f"{path}: not a readable MCAP recording, truncated or corrupt ({exc})") from exc


def retarget(key: str, session: str | None) -> str:
    """The same key under another session id (replay into a fresh session)."""
    if session is None:
        return key
    _, suffix = split_key(key)
    return f"{ROOT}/{session}/{suffix}"


#: Timestamp fields shifted by ``retime`` (every ``*_ts_ns`` of the messages).
TIMESTAMP_FIELDS = ("source_ts_ns", "publish_ts_ns", "measured_ts_ns")


def retime(data: bytes, offset_ns: int, to_session: str | None) -> bytes:
    """The payload with its timestamps shifted by ``offset_ns`` (and its session renamed), so
    that recorded input looks live to services that compare timestamps with the clock.
    Payloads that are not JSON objects are returned unchanged (a faithful replay of garbage)."""
    try:
        obj = json.loads(data)
    except ValueError:
        return data
    if not isinstance(obj, dict):
        return data
    for field in TIMESTAMP_FIELDS:
        if isinstance(obj.get(field), int) and obj[field] > 0:
            obj[field] += offset_ns
    if to_session is not None and "session" in obj:
        obj["session"] = to_session
    return json.dumps(obj, separators=(",", ":")).encode()


def replay(session: zenoh.Session, messages: Iterator[RecordedMessage], speed: float = 1.0,
           to_session: str | None = None, stop: threading.Event | None = None,
           live_timestamps: bool = True) -> int:
    """Publish recorded messages with their original spacing divided by ``speed``; returns the count.

    The spacing is the senders' (publish times): a recorder that fell behind and received a burst
    does not turn it into a burst on replay. Messages go out in the recording's order.

    With ``live_timestamps`` (default) every timestamp is shifted so that each message is as old,
    when it is replayed, as it was when it was recorded."""
    if speed <= 0:
        raise ValueError(f"speed must be positive, got {speed}")
    publishers: dict[str, zenoh.Publisher] = {}
    start_wall = time.perf_counter_ns()
    first_sent: int | None = None
    count = 0
    for msg in messages:
        if stop is not None and stop.is_set():
            break
        first_sent = msg.publish_time_ns if first_sent is None else first_sent
        due = start_wall + int((msg.publish_time_ns - first_sent) / speed)
        delay = due - time.perf_counter_ns()
        if delay > 0:
            time.sleep(delay / 1e9)
        key = retarget(msg.key, to_session)
        if key not in publishers:
            publishers[key] = session.declare_publisher(key, express=True)
        data = msg.data
        if live_timestamps or to_session is not None:
            # Each message is as old, relative to now, as it was when it was recorded.
            offset = time.time_ns() - msg.publish_time_ns if live_timestamps else 0
            data = retime(data, offset, to_session)
        publishers[key].put(data)
        count += 1
    return count
