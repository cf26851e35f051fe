"""Every Zenoh key expression of armband-teleop. All live under ``teleop/<session>/``.

| key                                  | message        | from        | rate     |
|--------------------------------------|----------------|-------------|----------|
| teleop/<s>/imu/upper                 | ImuSample      | ingest      | 50 Hz    |
| teleop/<s>/imu/forearm               | ImuSample      | ingest      | 50 Hz    |
| teleop/<s>/emg/raw                   | EmgFrame       | ingest      | 200 Hz   |
| teleop/<s>/emg/model                 | EmgModel       | teleop emg calibrate | on demand |
| teleop/<s>/grip                      | GripState      | emg         | 20 Hz    |
| teleop/<s>/arm/increment             | ArmIncrement   | kinematics  | 50 Hz    |
| teleop/<s>/robot/target              | RobotTarget    | sync        | 1 kHz    |
| teleop/<s>/robot/state               | RobotState     | robot       | 100 Hz   |
| teleop/<s>/cmd                       | Command        | operator    | on demand|
| teleop/<s>/truth/operator            | OperatorTruth  | ingest (virtual operator) | 100 Hz |
| teleop/<s>/task                      | TaskState      | robot (with --scene) | 10 Hz |
| teleop/<s>/stats/<service>           | ServiceStats   | every service | 1 Hz   |
| teleop/<s>/alive/<service>           | liveliness token | every service | -    |
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from schemas import messages as m

ROOT = "teleop"
DEFAULT_SESSION = "demo"  # what `teleop up`, docker-compose.yml and the docs use, so tools find it unasked
#: Liveliness tokens of every session (supervisors of several operator/robot pairs).
ALIVE_ALL_SESSIONS = f"{ROOT}/*/alive/*"
_SESSION_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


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
        return f"{self.prefix}/imu/{band}"

    @property
    def imu_upper(self) -> str:
        return self.imu("upper")

    @property
    def imu_forearm(self) -> str:
        return self.imu("forearm")

    @property
    def emg_raw(self) -> str:
        return f"{self.prefix}/emg/raw"

    @property
    def emg_model(self) -> str:
        return f"{self.prefix}/emg/model"

    @property
    def grip(self) -> str:
        return f"{self.prefix}/grip"

    @property
    def arm_increment(self) -> str:
        return f"{self.prefix}/arm/increment"

    @property
    def robot_target(self) -> str:
        return f"{self.prefix}/robot/target"

    @property
    def robot_state(self) -> str:
        return f"{self.prefix}/robot/state"

    @property
    def command(self) -> str:
        return f"{self.prefix}/cmd"

    @property
    def operator_truth(self) -> str:
        return f"{self.prefix}/truth/operator"

    @property
    def task(self) -> str:
        return f"{self.prefix}/task"

    def stats(self, service: str) -> str:
        return f"{self.prefix}/stats/{service}"

    @property
    def stats_all(self) -> str:
        return f"{self.prefix}/stats/*"

    def alive(self, service: str) -> str:
        return f"{self.prefix}/alive/{service}"

    @property
    def alive_all(self) -> str:
        return f"{self.prefix}/alive/*"


#: Message model of each key, by the part after ``teleop/<session>/`` (``*`` matches one chunk).
_MODEL_OF_SUFFIX: dict[str, type[m.Message]] = {
    "imu/upper": m.ImuSample,
    "imu/forearm": m.ImuSample,
    "emg/raw": m.EmgFrame,
    "emg/model": m.EmgModel,
    "grip": m.GripState,
    "arm/increment": m.ArmIncrement,
    "robot/target": m.RobotTarget,
    "robot/state": m.RobotState,
    "cmd": m.Command,
    "truth/operator": m.OperatorTruth,
    "task": m.TaskState,
    "stats/*": m.ServiceStats,
}


def split_key(key: str) -> tuple[str, str]:
    """``teleop/<session>/<suffix>`` -> (session, suffix); ValueError for a key outside teleop/."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"{key!r} is not a teleop/<session>/... key")
    return parts[1], parts[2]


def model_of(key: str) -> type[m.Message] | None:
    """The message model published on ``key``, or None for keys without one (liveliness)."""
    _, suffix = split_key(key)
    if suffix in _MODEL_OF_SUFFIX:
        return _MODEL_OF_SUFFIX[suffix]
    head, _, _ = suffix.rpartition("/")
    return _MODEL_OF_SUFFIX.get(f"{head}/*")
