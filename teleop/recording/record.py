"""Record every message of a session to MCAP (see the package doc for the file layout)."""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path

import zenoh
from mcap.writer import Writer

from schemas.keys import SessionKeys, model_of

log = logging.getLogger("recording")
PROFILE = "armband-teleop"


#: Samples the recorder may fall behind by before zenoh waits for it (~45 s of a whole session).
RECORDER_BACKLOG = 1 << 16


class McapRecorder:
    """Subscribes to ``teleop/<session>/**`` and writes each sample from its own thread.

    The samples wait in a native zenoh FIFO channel, not in a Python callback: zenoh's receive
    thread then never waits for the GIL, so a recorder whose process is short of CPU falls
    behind (log time = when it took the sample) instead of holding up its link. The router may
    still drop samples for a link that carries a whole session (~1.5 kHz, two thirds of it the
    1 kHz robot targets) when it is itself short of CPU (zenoh drops after 1 ms of a full
    queue); with ``inputs_session`` (a second session, its own link) the robot host's inputs
    (increments, grip, commands) come over a link as quiet as the sync's own, so a recording
    holds them as completely as the sync received them.
    Once subscribed it declares the liveliness token ``alive/recorder``, so that an operator can
    wait for it like for a service (``ingest --wait-for ...,recorder``) and nothing is missed."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: SessionKeys,
        path: Path,
        inputs_session: zenoh.Session | None = None,
    ):
        self.path = path
        self.count = 0
        self._file = open(path, "wb")
        self._writer = Writer(self._file)
        self._writer.start(profile=PROFILE)
        self._lock = threading.Lock()  # one MCAP writer, one thread per subscription
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        inputs = (keys.arm_increment, keys.grip, keys.command) if inputs_session is not None else ()
        self._subs = [
            (
                session.declare_subscriber(keys.all, zenoh.handlers.FifoChannel(RECORDER_BACKLOG)),
                set(inputs),
            )
        ]
        self._subs += [
            (
                inputs_session.declare_subscriber(
                    key, zenoh.handlers.FifoChannel(RECORDER_BACKLOG)
                ),
                set(),
            )
            for key in inputs
        ]
        self._threads = [
            threading.Thread(target=self._write_loop, args=sub, name="mcap-writer", daemon=True)
            for sub in self._subs
        ]
        for thread in self._threads:
            thread.start()
        self._token = session.liveliness().declare_token(keys.alive("recorder"))

    def _channel(self, key: str) -> int:
        if key not in self._channels:
            model = model_of(key)
            schema_id = 0
            if model is not None:
                if model.__name__ not in self._schemas:
                    self._schemas[model.__name__] = self._writer.register_schema(
                        name=model.__name__,
                        encoding="jsonschema",
                        data=json.dumps(model.model_json_schema()).encode(),
                    )
                schema_id = self._schemas[model.__name__]
            self._channels[key] = self._writer.register_channel(
                topic=key, message_encoding="json", schema_id=schema_id
            )
        return self._channels[key]

    def _write_loop(self, sub: zenoh.Subscriber, skip: set[str]) -> None:
        """``skip``: keys that another subscription records."""
        for sample in sub:  # ends when the subscriber is undeclared and the channel drained
            key = str(sample.key_expr)
            if sample.kind != zenoh.SampleKind.PUT or key in skip:
                continue
            log_time, data = time.time_ns(), sample.payload.to_bytes()
            publish_time = _publish_time(data, log_time)
            with self._lock:
                self._writer.add_message(
                    self._channel(key),
                    log_time=log_time,
                    data=data,
                    publish_time=publish_time,
                    sequence=self.count,
                )
                self.count += 1

    def close(self) -> None:
        self._token.undeclare()
        for sub, _ in self._subs:
            sub.undeclare()
        for thread in self._threads:
            thread.join()
        self._writer.finish()
        self._file.close()


def _publish_time(data: bytes, default: int) -> int:
    """The sender's publish_ts_ns, without validating the whole message."""
    try:
        value = json.loads(data).get("publish_ts_ns")
    except (ValueError, AttributeError):
        return default
    return value if isinstance(value, int) and value > 0 else default
