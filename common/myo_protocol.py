"""The Myo armband's public Bluetooth LE protocol (Thalmic Labs' myohw.h): UUIDs, commands,
payloads.

Pure encoding and decoding, no I/O: the hardware's public spec, shared by the ingest's driver
(``services.ingest.devices.myo``) and the simulated band that speaks it (``sim.myo_band``).

GATT characteristics: short ids inside the base UUID ``d506xxxx-a904-deb9-4748-2c7f4a124842``

    ==========================  ======  =====================================================
    control service             0x0001  advertised: a Myo is a device whose advertisement
                                        lists this service UUID
    firmware version            0x0201  read: 4 x uint16 little-endian major, minor, patch,
                                        hardware revision
    command                     0x0401  write: set mode, sleep mode, vibrate, ...
    IMU data                    0x0402  notify, 50 Hz: 10 x int16 little-endian (below)
    EMG data 0..3               0x0105  notify, each 2 samples x 8 channels of int8 counts;
                                0x0205  the four characteristics take turns, 200 Hz of
                                0x0305  samples in all (100 notifications per second)
                                0x0405
    battery level               0x2a19  read and notify: one byte, percent (the standard
                                        BLE battery service 0x180f)
    ==========================  ======  =====================================================

IMU payload: quaternion w, x, y, z (/16384, unit norm up to rounding; the band's orientation
w.r.t. its own inertial frame), accelerometer x, y, z (/2048, g), gyroscope x, y, z (/16, deg/s),
both in the band's frame.

Commands: ``[command, payload size, payload...]``: set mode ``[0x01, 0x03, emg, imu,
classifier]``; vibrate ``[0x03, 0x01, duration]``; set LED colours ``[0x06, 0x06, logo r g b,
bar r g b]``; set sleep mode ``[0x09, 0x01, mode]``: ``01`` never sleep (otherwise the band sleeps,
and drops the connection, after about 30 s without motion), ``00`` normal (what a driver leaves
behind, so an unused band does not drain).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

BASE_UUID = "d506{:04x}-a904-deb9-4748-2c7f4a124842"


def myo_uuid(short_id: int) -> str:
    """Full 128-bit UUID string of a Myo characteristic's 16-bit id, e.g. 0x0402 (IMU)."""
    return BASE_UUID.format(short_id)


CONTROL_SERVICE = myo_uuid(0x0001)
FIRMWARE_CHAR = myo_uuid(0x0201)
COMMAND_CHAR = myo_uuid(0x0401)
IMU_CHAR = myo_uuid(0x0402)
EMG_CHARS = tuple(myo_uuid(short) for short in (0x0105, 0x0205, 0x0305, 0x0405))
BATTERY_CHAR = "00002a19-0000-1000-8000-00805f9b34fb"

QUATERNION_SCALE = 16384.0
ACCEL_SCALE = 2048.0  # counts per g
GYRO_SCALE = 16.0  # counts per deg/s
IMU_RATE_HZ = 50.0
EMG_RATE_HZ = 200.0
EMG_SAMPLES_PER_NOTIFICATION = 2
EMG_CHANNELS = 8

_IMU = struct.Struct("<10h")
_FIRMWARE = struct.Struct("<4H")
_EMG = struct.Struct(f"<{EMG_SAMPLES_PER_NOTIFICATION * EMG_CHANNELS}b")

COMMAND_SET_MODE = 0x01
COMMAND_VIBRATE = 0x03
COMMAND_SET_LEDS = 0x06
COMMAND_SET_SLEEP_MODE = 0x09
#: Oldest firmware the driver accepts (major version): 0.x were developer pre-releases whose
#: protocol differs from myohw.h.
MIN_FIRMWARE_MAJOR = 1


class EmgMode(IntEnum):
    NONE = 0x00
    FILTERED = 0x02  # 200 Hz, filtered, not rectified
    RAW = 0x03  # 200 Hz, unfiltered


class ImuMode(IntEnum):
    NONE = 0x00
    DATA = 0x01  # orientation, accelerometer, gyroscope at 50 Hz


class ClassifierMode(IntEnum):
    DISABLED = 0x00
    ENABLED = 0x01


class SleepMode(IntEnum):
    NORMAL = 0x00
    NEVER_SLEEP = 0x01


class Vibration(IntEnum):
    NONE = 0x00
    SHORT = 0x01
    MEDIUM = 0x02
    LONG = 0x03


def set_mode_command(
    emg: EmgMode, imu: ImuMode, classifier: ClassifierMode = ClassifierMode.DISABLED
) -> bytes:
    """``[0x01, 0x03, emg, imu, classifier]``: what the band streams."""
    return bytes([COMMAND_SET_MODE, 3, EmgMode(emg), ImuMode(imu), ClassifierMode(classifier)])


def sleep_mode_command(mode: SleepMode = SleepMode.NEVER_SLEEP) -> bytes:
    """``[0x09, 0x01, mode]``; the default keeps the band awake while it streams."""
    return bytes([COMMAND_SET_SLEEP_MODE, 1, SleepMode(mode)])


def vibrate_command(duration: Vibration = Vibration.MEDIUM) -> bytes:
    """``[0x03, 0x01, duration]``: buzz the band (to find which one it is)."""
    return bytes([COMMAND_VIBRATE, 1, Vibration(duration)])


def leds_command(logo_rgb: tuple[int, int, int], bar_rgb: tuple[int, int, int]) -> bytes:
    """``[0x06, 0x06, logo r, g, b, bar r, g, b]``: the logo's and the status bar's colours
    (0-255)."""
    colours = [*logo_rgb, *bar_rgb]
    if len(colours) != 6 or not all(0 <= c <= 255 for c in colours):
        raise ValueError(
            f"LED colours must be two (r, g, b) triples of 0-255, got {logo_rgb}, {bar_rgb}"
        )
    return bytes([COMMAND_SET_LEDS, 6, *colours])


@dataclass(frozen=True)
class Command:
    """A decoded command write: its code and payload (what the band does with it)."""

    code: int
    payload: bytes


def decode_command(data: bytes) -> Command:
    """``[command, payload size, payload...]``; ValueError if the size byte does not match."""
    if len(data) < 2 or data[1] != len(data) - 2:
        raise ValueError(
            f"malformed command {data.hex()}: [command, payload size, payload...] expected"
        )
    return Command(data[0], bytes(data[2:]))


@dataclass(frozen=True)
class FirmwareVersion:
    """The band's firmware version (characteristic 0x0201)."""

    major: int
    minor: int
    patch: int
    hardware_rev: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}"

    @property
    def supported(self) -> bool:
        return self.major >= MIN_FIRMWARE_MAJOR

    def encode(self) -> bytes:
        return _FIRMWARE.pack(self.major, self.minor, self.patch, self.hardware_rev)


def decode_firmware(payload: bytes) -> FirmwareVersion:
    """Decode the 8-byte firmware version; ValueError for any other length."""
    if len(payload) != _FIRMWARE.size:
        raise ValueError(f"firmware version has {len(payload)} bytes, expected {_FIRMWARE.size}")
    return FirmwareVersion(*_FIRMWARE.unpack(payload))


@dataclass(frozen=True)
class ImuData:
    """One decoded IMU notification."""

    quaternion: np.ndarray  # (4,) w x y z, as sent (not renormalised)
    accel_g: np.ndarray  # (3,) [g], band frame
    gyro_dps: np.ndarray  # (3,) [deg/s], band frame


def encode_imu(quaternion, accel_g, gyro_dps) -> bytes:
    """The 20-byte IMU notification of a quaternion (w x y z), accelerometer [g] and gyroscope
    [deg/s], rounded and saturated to int16 as the band does."""
    values = np.concatenate(
        [
            np.asarray(quaternion, float) * QUATERNION_SCALE,
            np.asarray(accel_g, float) * ACCEL_SCALE,
            np.asarray(gyro_dps, float) * GYRO_SCALE,
        ]
    )
    return _IMU.pack(*np.clip(np.round(values), -32768, 32767).astype(int).tolist())


def encode_emg(samples) -> bytes:
    """The 16-byte EMG notification of (2, 8) int8 counts, oldest sample first."""
    counts = np.asarray(samples)
    if counts.shape != (EMG_SAMPLES_PER_NOTIFICATION, EMG_CHANNELS):
        raise ValueError(
            f"an EMG notification holds {EMG_SAMPLES_PER_NOTIFICATION} "
            f"x {EMG_CHANNELS} samples, got {counts.shape}"
        )
    return _EMG.pack(*np.clip(counts, -128, 127).astype(int).ravel().tolist())


def decode_imu(payload: bytes) -> ImuData:
    """Decode a 20-byte IMU notification; ValueError for any other length."""
    if len(payload) != _IMU.size:
        raise ValueError(f"IMU notification has {len(payload)} bytes, expected {_IMU.size}")
    raw = np.array(_IMU.unpack(payload), dtype=float)
    return ImuData(raw[0:4] / QUATERNION_SCALE, raw[4:7] / ACCEL_SCALE, raw[7:10] / GYRO_SCALE)


def decode_emg(payload: bytes) -> np.ndarray:
    """Decode a 16-byte EMG notification into (2, 8) int8 counts, oldest sample first."""
    if len(payload) != _EMG.size:
        raise ValueError(f"EMG notification has {len(payload)} bytes, expected {_EMG.size}")
    return np.array(_EMG.unpack(payload), dtype=np.int8).reshape(
        EMG_SAMPLES_PER_NOTIFICATION, EMG_CHANNELS
    )


def decode_battery(payload: bytes) -> int:
    """Battery level [%] from the one-byte battery characteristic."""
    if len(payload) != 1:
        raise ValueError(f"battery level has {len(payload)} bytes, expected 1")
    return payload[0]
