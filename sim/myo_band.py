"""A simulated Myo armband's GATT side: what a central sees of it over the radio
(``sim.band_radio``).

It advertises (name, address, RSSI, the control service UUID d5060001-...), answers reads of the
firmware version (0x0201) and battery level (0x2a19), obeys command writes (0x0401: set mode,
vibrate, LEDs, sleep mode; ``common.myo_protocol``) and, once a central enabled notifications and
set the modes, sends IMU (0x0402) and EMG (0x0105-0x0405, in turn) notifications of the samples the
world hands it (:meth:`sample_imu`, :meth:`sample_emg`) as bytes, queued until a connection
event carries them (the radio drains :meth:`take`). It keeps what the central did to it
(vibrations, LEDs, last sleep mode) for tests and the log.

The band has no sample clock in its notifications (like the real one): the host sees only when
they arrive.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from common import myo_protocol as proto
from common.quaternion import to_rotation

log = logging.getLogger(__name__)

#: Notifications a band buffers while the link cannot carry them; older ones are lost [count].
BUFFER_NOTIFICATIONS = 64


@dataclass
class MyoBandState:
    """What centrals did to the band."""

    emg_mode: int = proto.EmgMode.NONE
    imu_mode: int = proto.ImuMode.NONE
    sleep_mode: int = proto.SleepMode.NORMAL
    vibrations: list[int] = field(default_factory=list)
    leds: tuple[tuple[int, ...], tuple[int, ...]] | None = None
    subscribed: set[str] = field(default_factory=set)


class SimulatedMyo:
    """One simulated band; thread-safe
    (the world samples on its thread, the radio serves on its own)."""

    def __init__(
        self,
        address: str,
        name: str = "Myo",
        rssi_dbm: int = -60,
        battery_pct: int = 90,
        firmware: proto.FirmwareVersion = proto.FirmwareVersion(1, 5, 1970, 2),
    ):
        self.address = address
        self.name = name
        self.rssi_dbm = rssi_dbm
        self.firmware = firmware
        self.battery_pct = battery_pct
        self.state = MyoBandState()
        self.counts: Counter = Counter()
        self._lock = threading.Lock()
        self._queue: deque[tuple[str, bytes]] = deque()
        self._emg_turn = 0

    # -- advertising ---------------------------------------------------------------------------
    def advertisement(self) -> dict:
        return {
            "op": "adv",
            "name": self.name,
            "address": self.address,
            "rssi": self.rssi_dbm,
            "service_uuids": [proto.CONTROL_SERVICE],
        }

    # -- GATT ----------------------------------------------------------------------------------
    def read(self, char: str) -> bytes:
        if char == proto.FIRMWARE_CHAR:
            return self.firmware.encode()
        if char == proto.BATTERY_CHAR:
            return bytes([self.battery_pct])
        raise KeyError(f"no readable characteristic {char}")

    def write(self, char: str, data: bytes) -> None:
        if char != proto.COMMAND_CHAR:
            raise KeyError(f"no writable characteristic {char}")
        command = proto.decode_command(data)
        with self._lock:
            s = self.state
            if command.code == proto.COMMAND_SET_MODE and len(command.payload) == 3:
                s.emg_mode, s.imu_mode = command.payload[0], command.payload[1]
            elif command.code == proto.COMMAND_VIBRATE and len(command.payload) == 1:
                s.vibrations.append(command.payload[0])
                log.info("band %s vibrates (%d)", self.address, command.payload[0])
            elif command.code == proto.COMMAND_SET_LEDS and len(command.payload) == 6:
                s.leds = (tuple(command.payload[:3]), tuple(command.payload[3:]))
            elif command.code == proto.COMMAND_SET_SLEEP_MODE and len(command.payload) == 1:
                s.sleep_mode = command.payload[0]
            else:
                self.counts["unknown_commands"] += 1
                return
            self.counts[f"command_{command.code:02x}"] += 1

    def subscribe(self, char: str) -> None:
        if char not in (proto.IMU_CHAR, proto.BATTERY_CHAR, *proto.EMG_CHARS):
            raise KeyError(f"no notifying characteristic {char}")
        with self._lock:
            self.state.subscribed.add(char)

    def on_disconnect(self) -> None:
        """The link is gone: streaming stops, modes and subscriptions reset;
        the sleep mode stays."""
        with self._lock:
            self.state.subscribed.clear()
            self.state.emg_mode = proto.EmgMode.NONE
            self.state.imu_mode = proto.ImuMode.NONE
            self._queue.clear()

    @property
    def streaming_imu(self) -> bool:
        with self._lock:
            return (
                self.state.imu_mode == proto.ImuMode.DATA
                and proto.IMU_CHAR in self.state.subscribed
            )

    # -- the world's samples -----------------------------------------------------------------------
    def sample_imu(self, quaternion: np.ndarray, gyro_dps: np.ndarray) -> None:
        """The band's fusion output: quaternion (w x y z) w.r.t. its Σ_I and the gyroscope [deg/s,
        band frame]; the accelerometer gives gravity only (1 g up at rest, in the band's frame)."""
        q = np.asarray(quaternion, float)
        accel_g = to_rotation(q).inv().apply([0.0, 0.0, 1.0])
        if self.streaming_imu:
            self._enqueue(proto.IMU_CHAR, proto.encode_imu(q, accel_g, gyro_dps))

    def sample_emg(self, frame: np.ndarray) -> None:
        """Two EMG samples (2, 8) int8, sent if raw or filtered EMG is on."""
        with self._lock:
            on = self.state.emg_mode in (proto.EmgMode.RAW, proto.EmgMode.FILTERED)
            char = proto.EMG_CHARS[self._emg_turn]
            subscribed = char in self.state.subscribed
            self._emg_turn = (self._emg_turn + 1) % len(proto.EMG_CHARS)
        if on and subscribed:
            self._enqueue(char, proto.encode_emg(frame))

    def set_battery(self, pct: int) -> None:
        with self._lock:
            changed, self.battery_pct = pct != self.battery_pct, pct
            notify = changed and proto.BATTERY_CHAR in self.state.subscribed
        if notify:
            self._enqueue(proto.BATTERY_CHAR, bytes([pct]))

    def _enqueue(self, char: str, payload: bytes) -> None:
        with self._lock:
            if len(self._queue) >= BUFFER_NOTIFICATIONS:
                self._queue.popleft()
                self.counts["overflowed"] += 1
            self._queue.append((char, payload))

    def take(self, n: int) -> list[tuple[str, bytes]]:
        """Up to ``n`` queued notifications, oldest first (what one connection event carries)."""
        with self._lock:
            return [self._queue.popleft() for _ in range(min(n, len(self._queue)))]
