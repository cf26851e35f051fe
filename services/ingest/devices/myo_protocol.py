"""The Myo armband's public Bluetooth LE protocol (Thalmic Labs' myohw.h): UUIDs, commands, payloads.

Pure encoding and decoding, no I/O (the Bluetooth side is ``devices.myo``).

GATT characteristics: short ids inside the base UUID ``d506xxxx-a904-deb9-4748-2c7f4a124842``

    ==========================  ======  =====================================================
    command                     0x0401  write: set mode, sleep mode, vibrate, ...
    IMU data                    0x0402  notify, 50 Hz: 10 x int16 little-endian (below)
    EMG data 0..3               0x0105  notify, each 2 samples x 8 channels of int8 counts;
                                0x0205  the four characteristics take turns, 200 Hz of
                                0x0305  samples in all (100 notifications per second)
                                0x0405
    battery level               0x2a19  read: one byte, percent (the standard BLE UUID)
    ==========================  ======  =====================================================

IMU payload: quaternion w, x, y, z (/16384, unit norm up to rounding; the band's orientation
w.r.t. its own inertial frame), accelerometer x, y, z (/2048, g), gyroscope x, y, z (/16, deg/s),
both in the band's frame.

Commands: ``[command, payload size, payload...]``: set mode ``[0x01, 0x03, emg, imu,
classifier]``; set sleep mode ``[0x09, 0x01, 0x01]`` = never sleep (otherwise the band sleeps, and
drops the connection, after about 30 s without motion).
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
_EMG = struct.Struct(f"<{EMG_SAMPLES_PER_NOTIFICATION * EMG_CHANNELS}b")

COMMAND_SET_MODE = 0x01
COMMAND_SET_SLEEP_MODE = 0x09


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


def set_mode_command(emg: EmgMode, imu: ImuMode, classifier: ClassifierMode = ClassifierMode.DISABLED) -> bytes:
    """``[0x01, 0x03, emg, imu, classifier]``: what the band streams."""
    return bytes([COMMAND_SET_MODE, 3, EmgMode(emg), ImuMode(imu), ClassifierMode(classifier)])


def sleep_mode_command(mode: SleepMode = SleepMode.NEVER_SLEEP) -> bytes:
    """``[0x09, 0x01, mode]``; the default keeps the band awake while it streams."""
    return bytes([COMMAND_SET_SLEEP_MODE, 1, SleepMode(mode)])


@dataclass(frozen=True)
class ImuData:
    """One decoded IMU notification."""

    quaternion: np.ndarray  # (4,) w x y z, as sent (not renormalised)
    accel_g: np.ndarray  # (3,) [g], band frame
    gyro_dps: np.ndarray  # (3,) [deg/s], band frame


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
    return np.array(_EMG.unpack(payload), dtype=np.int8).reshape(EMG_SAMPLES_PER_NOTIFICATION, EMG_CHANNELS)


def decode_battery(payload: bytes) -> int:
    """Battery level [%] from the one-byte battery characteristic."""
    if len(payload) != 1:
        raise ValueError(f"battery level has {len(payload)} bytes, expected 1")
    return payload[0]
