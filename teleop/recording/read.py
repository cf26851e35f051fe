"""Read an MCAP recording back: its messages in log-time order, filtered by key."""

from __future__ import annotations

import fnmatch
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from schemas.keys import split_key


@dataclass(frozen=True)
class RecordedMessage:
    key: str
    log_time_ns: int  # when the recorder received it
    publish_time_ns: int  # when the sender sent it (its publish_ts_ns), else the log time
    data: bytes
    replay_ns: int = 0  # the recorded instant to replay it at, if not its publish time

    @property
    def due_ns(self) -> int:
        return self.replay_ns or self.publish_time_ns


def selected(suffix: str, include: list[str] | None, exclude: list[str] | None) -> bool:
    return (not include or any(fnmatch.fnmatch(suffix, p) for p in include)) and not (
        exclude and any(fnmatch.fnmatch(suffix, p) for p in exclude)
    )


def read_recording(
    path: Path, include: list[str] | None = None, exclude: list[str] | None = None
) -> Iterator[RecordedMessage]:
    """Messages of an MCAP recording in log-time order; ValueError on a file that is not one.

    ``include``/``exclude`` are glob patterns on the key's suffix after ``teleop/<session>/``
    (e.g. ``imu/*``). The reader skips the other channels' chunks where the file's index allows:
    a few increments among a minute of 1 kHz robot targets come out at once.
    """
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            topics = (
                None
                if summary is None
                else [
                    c.topic
                    for c in summary.channels.values()
                    if selected(split_key(c.topic)[1], include, exclude)
                ]
            )
            if topics == []:
                return
            for _, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
                if selected(split_key(channel.topic)[1], include, exclude):
                    yield RecordedMessage(
                        channel.topic, message.log_time, message.publish_time, message.data
                    )
    except (McapError, EOFError, struct.error, ValueError) as exc:  # struct.error: file cut short
        raise ValueError(
            f"{path}: not a readable MCAP recording, truncated or corrupt ({exc})"
        ) from exc
