"""Every Zenoh key expression of armband-teleop. All live under ``teleop/<session>/``.

Which keys there are, with their message models, publishers, subscribers and rates, is the
topic registry's (``schemas.topics``); the helpers here spell them for one session.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from schemas import messages as m
from schemas.topics import OWN_NAME, topic, topic_of_suffix

ROOT = "teleop"
DEFAULT_SESSION = (
    "demo"  # what `teleop up`, docker-compose.yml and the docs use, so tools find it unasked
)
#: Liveliness tokens of every session (supervisors of several operator/robot pairs).
ALIVE_ALL_SESSIONS = f"{ROOT}/*/alive/*"
_SESSION_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def _key(topic_key: str) -> property:
    """A property spelling registered topic ``topic_key``
    (every publisher's, for a per-publisher key)."""
    topic(topic_key)  # a key the registry does not have fails here, at import
    return property(lambda self: self.key(topic_key), doc=f"``teleop/<session>/{topic_key}``")


@dataclass(frozen=True)
class SessionKeys:
    """The key expressions of one teleoperation session."""

    session: str = DEFAULT_SESSION

    def __post_init__(self) -> None:
        if not _SESSION_RE.match(self.session):
            raise ValueError(f"invalid session id {self.session!r}: use 1-64 of [A-Za-z0-9_-]")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.session}"

    @property
    def all(self) -> str:
        """Every key of the session (recorders, viewers)."""
        return f"{self.prefix}/**"

    def imu(self, band: str) -> str:
        return self.key(topic(f"imu/{band}").key)

    imu_upper = _key("imu/upper")
    imu_forearm = _key("imu/forearm")
    emg_raw = _key("emg/raw")
    emg_model = _key("emg/model")
    grip = _key("grip")
    arm_increment = _key("arm/increment")
    robot_target = _key("robot/target")
    robot_state = _key("robot/state")
    command = _key("cmd")
    operator_truth = _key("truth/operator")
    task = _key("task")

    def stats(self, service: str) -> str:
        return self.key(f"stats/{OWN_NAME}", service)

    stats_all = _key(f"stats/{OWN_NAME}")

    def alive(self, service: str) -> str:
        return self.key(f"alive/{OWN_NAME}", service)

    alive_all = _key(f"alive/{OWN_NAME}")

    def key(self, topic_key: str, name: str = "*") -> str:
        """The key of registered topic ``topic_key`` in this session
        (``name``: a publisher's own)."""
        return f"{self.prefix}/{topic(topic_key).suffix(name)}"


def split_key(key: str) -> tuple[str, str]:
    """``teleop/<session>/<suffix>`` -> (session, suffix); ValueError for a key outside teleop/."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"{key!r} is not a teleop/<session>/... key")
    return parts[1], parts[2]


def model_of(key: str) -> type[m.Message] | None:
    """The message model published on ``key``, or None for keys without one (liveliness)."""
    registered = topic_of_suffix(split_key(key)[1])
    return registered.model if registered else None
