"""Myo protocol vectors (derived from the public protocol with struct) and the BLE device's
connection handling against a fake radio
(the only test double: everything above the radio is the real device)."""

from __future__ import annotations

import asyncio
import inspect
import logging
import struct
import threading
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common import myo_protocol as proto
from schemas.messages import Band
from services.ingest.devices.myo import MyoDevice

UPPER, FOREARM = "C0:00:00:00:00:01", "C0:00:00:00:00:02"


# -- protocol ------------------------------------------------------------------------------------
def test_uuids_follow_the_myo_base_uuid():
    assert proto.IMU_CHAR == "d5060402-a904-deb9-4748-2c7f4a124842"
    assert proto.COMMAND_CHAR == "d5060401-a904-deb9-4748-2c7f4a124842"
    assert proto.EMG_CHARS == tuple(
        f"d506{h}05-a904-deb9-4748-2c7f4a124842" for h in ("01", "02", "03", "04")
    )
    assert proto.BATTERY_CHAR.startswith("00002a19-")


def test_command_bytes():
    assert proto.set_mode_command(proto.EmgMode.RAW, proto.ImuMode.DATA) == bytes(
        [0x01, 0x03, 0x03, 0x01, 0x00]
    )
    assert proto.set_mode_command(proto.EmgMode.NONE, proto.ImuMode.DATA) == bytes(
        [0x01, 0x03, 0x00, 0x01, 0x00]
    )
    assert proto.sleep_mode_command() == bytes([0x09, 0x01, 0x01])
    with pytest.raises(ValueError):
        proto.set_mode_command(0x07, proto.ImuMode.DATA)  # not an EMG mode


def test_imu_literal_vector():
    # w = 16384 (1.0), accel z = 2048 (1 g), gyro x = 16 (1 deg/s), gyro y = -16:
    # little-endian int16.
    payload = bytes.fromhex("00400000000000000000000000081000f0ff0000")
    imu = proto.decode_imu(payload)
    np.testing.assert_array_equal(imu.quaternion, [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(imu.accel_g, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(imu.gyro_dps, [1.0, -1.0, 0.0])


def test_imu_decodes_packed_quaternions_accel_and_gyro():
    rng = np.random.default_rng(3)
    for q in Rotation.random(50, random_state=4).as_quat(scalar_first=True):
        accel = rng.uniform(-8, 8, 3)
        gyro = rng.uniform(-1000, 1000, 3)
        counts = np.concatenate(
            [np.round(q * 16384), np.round(accel * 2048), np.round(gyro * 16)]
        ).astype(int)
        counts = np.clip(counts, -32768, 32767)
        imu = proto.decode_imu(struct.pack("<10h", *counts))
        np.testing.assert_allclose(imu.quaternion, q, atol=0.5 / 16384)
        np.testing.assert_allclose(imu.accel_g, np.clip(accel, -16, 16), atol=0.5 / 2048)
        np.testing.assert_allclose(imu.gyro_dps, gyro, atol=0.5 / 16)
    with pytest.raises(ValueError, match="20"):
        proto.decode_imu(bytes(19))


def test_emg_decodes_two_samples_of_eight_signed_channels():
    values = [-128, -1, 0, 1, 2, 50, 127, -60, 10, 20, 30, 40, -10, -20, -30, -40]
    emg = proto.decode_emg(struct.pack("<16b", *values))
    assert emg.dtype == np.int8 and emg.shape == (2, 8)
    np.testing.assert_array_equal(emg[0], values[:8])  # oldest sample first
    np.testing.assert_array_equal(emg[1], values[8:])
    with pytest.raises(ValueError):
        proto.decode_emg(bytes(17))
    assert proto.decode_battery(bytes([87])) == 87


# -- the device against a fake radio ------------------------------------------------------------
class FakeRadio:
    """Test double of the Bluetooth radio: one band per address; can refuse and drop connections."""

    def __init__(self, refuse: dict[str, int] | None = None, always_refuse: set[str] = frozenset()):
        self.refuse = dict(refuse or {})  # address -> attempts still to refuse
        self.always_refuse = always_refuse
        self.attempts: dict[str, int] = {}
        self.transports: list[FakeTransport] = []
        self._lock = threading.Lock()

    def factory(self, address, on_disconnect):
        transport = FakeTransport(self, address, on_disconnect)
        with self._lock:
            self.transports.append(transport)
        return transport

    def connected(self, address) -> list[FakeTransport]:
        with self._lock:
            return [t for t in self.transports if t.address == address and t.was_connected]

    def current(self, address) -> FakeTransport:
        return self.connected(address)[-1]


class FakeTransport:
    def __init__(self, radio: FakeRadio, address: str, on_disconnect):
        self.radio, self.address, self.on_disconnect = radio, address, on_disconnect
        self.writes: list[tuple[str, bytes]] = []
        self.notify: dict[str, object] = {}
        self.was_connected = self.closed = False
        self.loop = None

    async def connect(self):
        self.radio.attempts[self.address] = self.radio.attempts.get(self.address, 0) + 1
        if self.address in self.radio.always_refuse or self.radio.refuse.get(self.address, 0) > 0:
            self.radio.refuse[self.address] = self.radio.refuse.get(self.address, 0) - 1
            raise OSError("le-connection-abort-by-local")
        self.loop = asyncio.get_running_loop()
        self.was_connected = True

    async def disconnect(self):
        self.closed = True

    async def write(self, char, data):
        self.writes.append((char, bytes(data)))

    async def read(self, char):
        if char == proto.FIRMWARE_CHAR:
            return proto.FirmwareVersion(1, 5, 1970, 2).encode()
        assert char == proto.BATTERY_CHAR
        return bytes([87])

    async def request_connection_interval(self, min_ms, max_ms):
        return None

    async def start_notify(self, char, callback):
        self.notify[char] = callback

    # what the band does
    def send(self, char, payload: bytes) -> None:
        """A notification arrives (on the event loop thread, as with bleak)."""
        done = threading.Event()
        self.loop.call_soon_threadsafe(lambda: (self.notify[char](payload), done.set()))
        assert done.wait(2)

    def drop(self) -> None:
        self.on_disconnect()


def wait_until(condition, timeout_s=5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return condition()


def imu_payload(q) -> bytes:
    return struct.pack("<10h", *np.round(np.asarray(q) * 16384).astype(int), 0, 0, 2048, 16, 0, 0)


def make_device(radio: FakeRadio, **kw) -> MyoDevice:
    kw = {"silence_timeout_s": None, "connect_timeout_s": 5.0, **kw}
    return MyoDevice(
        UPPER,
        FOREARM,
        transport_factory=radio.factory,
        backoff_initial_s=0.01,
        backoff_max_s=0.04,
        **kw,
    )


@pytest.fixture
def radio_and_device():
    radio = FakeRadio()
    device = make_device(radio)
    device.connect()
    yield radio, device
    device.disconnect()


def test_connect_configures_each_band_and_streams_emg_from_the_forearm_only(radio_and_device):
    radio, device = radio_and_device
    upper, forearm = radio.current(UPPER), radio.current(FOREARM)
    assert upper.writes == [
        (proto.COMMAND_CHAR, bytes([9, 1, 1])),
        (proto.COMMAND_CHAR, bytes([1, 3, 0, 1, 0])),
    ]
    assert forearm.writes == [
        (proto.COMMAND_CHAR, bytes([9, 1, 1])),
        (proto.COMMAND_CHAR, bytes([1, 3, 3, 1, 0])),
    ]
    assert set(upper.notify) == {proto.IMU_CHAR, proto.BATTERY_CHAR}
    assert set(forearm.notify) == {proto.IMU_CHAR, proto.BATTERY_CHAR, *proto.EMG_CHARS}
    counters = device.counters()
    assert counters["myo_upper_battery_pct"] == 87 and counters["myo_forearm_connected"] == 1


def test_notifications_become_band_samples_and_emg_chunks(radio_and_device):
    radio, device = radio_and_device
    q = Rotation.from_euler("zyx", [30, -20, 10], degrees=True).as_quat(scalar_first=True)
    radio.current(UPPER).send(proto.IMU_CHAR, imu_payload(q))
    radio.current(FOREARM).send(proto.IMU_CHAR, imu_payload(-q))
    radio.current(FOREARM).send(proto.EMG_CHARS[2], struct.pack("<16b", *range(-8, 8)))
    reading = device.read()
    assert [s.band for s in reading.imu] == [Band.UPPER, Band.FOREARM]
    np.testing.assert_allclose(reading.imu[0].quaternion, q, atol=1e-4)
    assert abs(np.linalg.norm(reading.imu[1].quaternion) - 1.0) < 1e-12  # renormalised
    np.testing.assert_allclose(reading.imu[0].accel_g, [0, 0, 1])
    np.testing.assert_allclose(reading.imu[0].gyro_dps, [1, 0, 0])
    assert len(reading.emg) == 1 and reading.emg[0].samples.shape == (2, 8)
    np.testing.assert_array_equal(reading.emg[0].samples.ravel(), np.arange(-8, 8))
    assert not device.read()  # drained


def test_malformed_notifications_are_counted_and_dropped(radio_and_device):
    radio, device = radio_and_device
    radio.current(UPPER).send(proto.IMU_CHAR, bytes(7))
    radio.current(UPPER).send(proto.IMU_CHAR, imu_payload([0.5, 0.0, 0.0, 0.0]))  # norm 0.5
    radio.current(FOREARM).send(proto.EMG_CHARS[0], bytes(3))
    assert not device.read()
    c = device.counters()
    assert (
        c["myo_upper_malformed_imu"],
        c["myo_upper_bad_quaternion"],
        c["myo_forearm_malformed_emg"],
    ) == (1, 1, 1)


def test_timestamps_are_arrival_times_made_strictly_increasing():
    radio = FakeRadio()
    device = make_device(radio, clock=lambda: 1_000_000)  # a clock that does not advance
    device.connect()
    try:
        for _ in range(3):
            radio.current(UPPER).send(proto.IMU_CHAR, imu_payload([1, 0, 0, 0]))
        assert [s.source_ts_ns for s in device.read().imu] == [1_000_000, 1_000_001, 1_000_002]
    finally:
        device.disconnect()


def test_reconnects_after_a_drop_reconfigures_and_counts_it(radio_and_device, caplog):
    radio, device = radio_and_device
    caplog.set_level(logging.INFO, logger="services.ingest.devices.myo")
    first = radio.current(FOREARM)
    first.drop()
    assert wait_until(
        lambda: (
            len(radio.connected(FOREARM)) == 2 and device.counters()["myo_forearm_connected"] == 1
        )
    )
    second = radio.current(FOREARM)
    assert first.closed and second is not first
    assert second.writes == first.writes and set(second.notify) == set(first.notify)
    c = device.counters()
    assert (
        c["myo_forearm_drops"],
        c["myo_forearm_reconnects"],
        c.get("myo_upper_reconnects", 0),
    ) == (1, 1, 0)
    assert (
        "connection lost; reconnecting" in caplog.text
        and "reconnected (reconnect #1)" in caplog.text
    )
    second.send(proto.IMU_CHAR, imu_payload([1, 0, 0, 0]))  # data flows again
    assert [s.band for s in device.read().imu] == [Band.FOREARM]


def test_a_late_disconnect_of_a_closed_connection_leaves_the_current_one(radio_and_device):
    radio, device = radio_and_device
    first = radio.current(FOREARM)
    first.drop()
    assert wait_until(
        lambda: (
            len(radio.connected(FOREARM)) == 2 and device.counters()["myo_forearm_connected"] == 1
        )
    )
    first.drop()  # the stack reports the closed link's disconnect again, after the reconnect
    time.sleep(0.3)  # a wrongly lost connection would be dropped and retried within 0.05 s
    c = device.counters()
    assert (c["myo_forearm_drops"], c["myo_forearm_connected"]) == (1, 1)
    assert len(radio.connected(FOREARM)) == 2


def test_backs_off_while_attempts_fail_then_connects(caplog):
    caplog.set_level(logging.WARNING, logger="services.ingest.devices.myo")
    radio = FakeRadio(refuse={UPPER: 3})
    device = make_device(radio)
    device.connect()
    try:
        assert radio.attempts[UPPER] == 4 and radio.attempts[FOREARM] == 1
        assert device.counters()["myo_upper_connect_failures"] == 3
        assert caplog.text.count(f"upper band {UPPER}: connection attempt failed") == 3
        assert [device._backoff_s(k) for k in (1, 2, 3, 4)] == [
            0.01,
            0.02,
            0.04,
            0.04,
        ]  # doubling, capped
    finally:
        device.disconnect()


def test_connect_fails_clearly_when_a_band_never_answers():
    radio = FakeRadio(always_refuse={FOREARM})
    device = make_device(radio, connect_timeout_s=0.3)
    with pytest.raises(ConnectionError, match=f"forearm band {FOREARM}.*le-connection-abort"):
        device.connect()
    assert all(t.closed for t in radio.transports if t.was_connected)  # the upper band was released


def test_a_band_that_falls_silent_is_reconnected():
    radio = FakeRadio()
    device = make_device(radio, silence_timeout_s=0.2)
    device.connect()
    try:
        assert wait_until(
            lambda: (
                device.counters().get("myo_upper_silences", 0) >= 1
                and len(radio.connected(UPPER)) >= 2
            )
        )
    finally:
        device.disconnect()


def test_rejects_missing_or_equal_addresses():
    with pytest.raises(ValueError, match="--upper-address"):
        MyoDevice("", FOREARM)
    with pytest.raises(ValueError, match="same address"):
        MyoDevice(UPPER, UPPER.lower())


def test_bleak_api_used_by_the_transport_exists():
    """BleakTransport calls these bleak 3.x signatures; fail loudly if an upgrade changes them."""
    from bleak import BleakClient

    assert {"disconnected_callback", "timeout"} <= set(
        inspect.signature(BleakClient.__init__).parameters
    )
    assert "response" in inspect.signature(BleakClient.write_gatt_char).parameters
    assert "callback" in inspect.signature(BleakClient.start_notify).parameters


def test_real_bleak_without_a_radio_fails_with_the_stack_error():
    """The real transport, here without a usable Bluetooth adapter: a clear ConnectionError,
    no hang."""
    device = MyoDevice(
        UPPER, FOREARM, connect_timeout_s=1.0, backoff_initial_s=0.1, backoff_max_s=0.2
    )
    with pytest.raises(ConnectionError, match="upper band"):
        device.connect()


def test_bluez_connection_interval_defaults_are_set_where_permitted(tmp_path):
    """The kernel's defaults for new LE connections (debugfs, units of 1.25 ms):
    written max first."""
    from services.ingest.devices.ble import bluez_interval_settings

    adapter = tmp_path / "hci0"
    adapter.mkdir()
    (adapter / "conn_min_interval").write_text("24")
    (adapter / "conn_max_interval").write_text("40")
    lines = bluez_interval_settings(7.5, 15.0, debugfs=tmp_path)
    assert (
        (adapter / "conn_min_interval").read_text(),
        (adapter / "conn_max_interval").read_text(),
    ) == ("6", "12")
    assert lines == ["hci0: connection interval 7.5-15 ms for new connections"]
    missing = bluez_interval_settings(7.5, 15.0, debugfs=tmp_path / "nothing")
    assert "conn_min_interval to 6 and conn_max_interval to 12" in missing[0]
    assert "MinConnectionInterval=6 and MaxConnectionInterval=12" in missing[0]
