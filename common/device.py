"""The input-device contract of the ingest (real devices) and of sim (simulated ones),
in the spirit of LeRobot's devices.

A device is whatever produces the bands' data: the virtual operator, a recording, a Myo over
Bluetooth LE, an LSL inlet. Each is one file with one class implementing :class:`Device`:

    device.connect()        # open it; the device's clock starts
    device.calibrate()      # its own preparation, if any (e.g. set the band's modes)
    while ...:
        reading = device.read()   # everything that arrived since the last call
    device.disconnect()

The node (``common.device_node``) turns a :class:`Reading` into bus messages; devices know
nothing of Zenoh. Timestamps are epoch nanoseconds (``time.time_ns()``); ``source_ts_ns`` is when
the sensor sampled, not when the host received it. Quaternions (w, x, y, z) w.r.t. the band's
own inertial frame.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from common.counters import Counters
from schemas.messages import Band, CommandKind


@dataclass(frozen=True)
class BandSample:
    """One IMU sample of one band (becomes an ImuSample)."""

    band: Band
    source_ts_ns: int
    quaternion: np.ndarray  # (4,) w x y z
    gyro_dps: np.ndarray | None = None
    accel_g: np.ndarray | None = None


@dataclass(frozen=True)
class EmgChunk:
    """Consecutive EMG samples of the forearm band (becomes an EmgFrame)."""

    source_ts_ns: int  # time of the last sample
    samples: np.ndarray  # (n, 8) int8 counts
    sample_rate_hz: float = 200.0


@dataclass(frozen=True)
class TruthSample:
    """Ground truth of a simulated operator (becomes an OperatorTruth)."""

    source_ts_ns: int
    wrist_position_m: np.ndarray  # (3,) Σ_S
    forearm_quaternion: np.ndarray  # (4,) Σ_S
    grip_intent: bool


@dataclass(frozen=True)
class ScriptCommand:
    """A command the (simulated) operator gives, e.g. closing the clutch."""

    source_ts_ns: int
    kind: CommandKind
    issuer: str = (
        "virtual-operator"  # who gave it (Command.issuer): the script, a clutch gesture, ...
    )


@dataclass(frozen=True)
class PoseSample:
    """A hand pose a device measures itself (a haptic stylus), in Σ_S; becomes an ArmIncrement."""

    source_ts_ns: int
    position_m: np.ndarray  # (3,)
    quaternion: np.ndarray  # (4,) w x y z


@dataclass(frozen=True)
class GripSample:
    """A grip decision a device makes itself (a gripper button); becomes a GripState."""

    source_ts_ns: int
    closed: bool


@dataclass
class Reading:
    """What arrived since the previous :meth:`Device.read`, each list in arrival order."""

    imu: list[BandSample] = field(default_factory=list)
    emg: list[EmgChunk] = field(default_factory=list)
    truth: list[TruthSample] = field(default_factory=list)
    commands: list[ScriptCommand] = field(default_factory=list)
    poses: list[PoseSample] = field(default_factory=list)
    grips: list[GripSample] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.imu or self.emg or self.truth or self.commands or self.poses or self.grips)


class Device(ABC):
    """An input device; see the module docstring for the life cycle."""

    name: str = "device"
    #: The kinds of what ``counters()`` returns, for a device that counts (common.counters).
    COUNTERS: Counters = Counters()

    def __init__(self) -> None:
        self.is_connected = False

    @abstractmethod
    def connect(self) -> None:
        """Open the device and start its clock; afterwards :meth:`read` returns data."""

    def calibrate(self) -> None:
        """The device's own preparation after connecting (none by default).

        The bands' offsets w.r.t. Σ_S are estimated downstream by the kinematics service, from
        the reference pose the operator holds at start.
        """
        return  # an optional hook: a no-op unless a subclass overrides it

    @abstractmethod
    def read(self) -> Reading:
        """Everything that arrived since the last call (possibly nothing); never blocks long."""

    @abstractmethod
    def disconnect(self) -> None:
        """Release the device; safe to call twice."""

    def next_due_ns(self) -> int | None:
        """When :meth:`read` will next have something, if the device knows (simulations,
        recordings); None: poll."""
        return None

    @property
    def finished(self) -> bool:
        """True once a finite source (a recording) has delivered everything."""
        return False
