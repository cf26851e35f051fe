"""The simulated Myo bands (sim/) over the local radio, read by the real driver and band tools.

Everything here is the production code on both sides of a real loopback TCP link: the driver
(``services.ingest.devices.myo``), the band tools, ``teleop bands``, the simulated bands and their
radio. Only the person is simulated (``sim.bands``), on a thread, in real time: an integration test
(seconds of streaming each), though in one process.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from common import myo_protocol as proto
from common.arm_model import ArmModel
from common.radio_link import parse_endpoint
from schemas.messages import Band
from services.ingest.devices.ble import LinkError, LocalRadio, LocalTransport
from services.ingest.devices.myo import FirmwareError, MyoDevice
from services.ingest.devices.myo_tools import decide_upper, identify, rotation_rates, scan_myos
from sim.band_radio import RadioParams
from sim.bands import FOREARM_ADDRESS, UPPER_ADDRESS, BandsParams, SimulatedBands
from sim.calibration_poses import CalibrationPoseScript
from teleop.cli import app
from tests.unit.test_devices_myo import wait_until


class World:
    """The simulated bands with the person moving (the sim process's loop, on a thread)."""

    def __init__(self, params: BandsParams = BandsParams(), radio: RadioParams = RadioParams()):
        self.sim = SimulatedBands(
            CalibrationPoseScript(ArmModel()), "paper", 0, params=params, radio=radio
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            self.sim.read()
            time.sleep(0.004)

    def __enter__(self) -> World:
        self.sim.connect()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2)
        self.sim.disconnect()

    @property
    def radio(self) -> LocalRadio:
        return LocalRadio(self.sim.endpoint)

    def band(self, band: Band):
        return self.sim.bands[band]


def driver(world: World, **kw) -> MyoDevice:
    return MyoDevice(
        UPPER_ADDRESS,
        FOREARM_ADDRESS,
        radio=world.radio,
        connect_timeout_s=10.0,
        backoff_initial_s=0.05,
        backoff_max_s=0.2,
        **kw,
    )


def drain(device: MyoDevice, seconds: float, timeout_s: float = 15.0):
    """What arrives over ``seconds`` of streaming from the first sample on (a loaded host starts
    the world late: up to ``timeout_s``)."""
    imu, emg = [], []
    start, deadline = None, time.monotonic() + timeout_s
    while time.monotonic() < deadline and (start is None or time.monotonic() < start + seconds):
        r = device.read()
        if r.imu and start is None:
            start = time.monotonic()
        imu += r.imu
        emg += r.emg
        time.sleep(0.01)
    return imu, emg


def test_the_driver_streams_both_bands_through_the_radio_stamping_arrival_times():
    with World() as world:
        device = driver(world)
        device.connect()
        try:
            before = time.time_ns()
            imu, emg = drain(device, 1.5)
            assert {s.band for s in imu} == {Band.UPPER, Band.FOREARM}
            assert len(emg) > 40  # 2-sample frames at 100 Hz (a loaded host runs the world late)
            for band in Band:
                stamps = [s.source_ts_ns for s in imu if s.band is band]
                assert (
                    np.all(np.diff(stamps) > 0) and stamps[0] >= before
                )  # arrival on the host's clock
            np.testing.assert_allclose([np.linalg.norm(s.quaternion) for s in imu], 1.0, atol=1e-9)
            assert world.band(Band.UPPER).state.emg_mode == proto.EmgMode.NONE
            assert world.band(Band.FOREARM).state.emg_mode == proto.EmgMode.RAW
            assert world.band(Band.FOREARM).state.sleep_mode == proto.SleepMode.NEVER_SLEEP
            c = device.counters()
            assert (
                c["myo_upper_interval_us"] == c["myo_forearm_interval_us"] == 7500
            )  # the shortest asked for and granted
            assert device.status()["upper"]["firmware"] == "1.5.1970"
        finally:
            device.disconnect()
        # shutdown leaves both bands in normal sleep, so they do not drain
        assert [world.band(b).state.sleep_mode for b in Band] == [proto.SleepMode.NORMAL] * 2


def test_connection_events_bunch_notifications_at_a_long_interval():
    with World(radio=RadioParams(stack_min_interval_ms=45.0)) as world:
        device = driver(world)
        device.connect()
        try:
            imu, _ = drain(device, 1.5)
        finally:
            device.disconnect()
    stamps = np.array([s.source_ts_ns for s in imu if s.band is Band.UPPER])
    gaps_ms = np.diff(stamps) / 1e6
    # IMU is sampled every 20 ms; arrival comes in connection events 45 ms apart: many samples
    # arrive within a millisecond of the previous one, and gaps of about an interval in between
    assert np.mean(gaps_ms < 1.0) > 0.3 and np.percentile(gaps_ms, 95) > 35


def test_emg_below_190_hz_for_a_second_is_counted_and_warned(caplog):
    caplog.set_level(logging.WARNING, logger="services.ingest.devices.myo")
    with World(
        radio=RadioParams(stack_min_interval_ms=45.0)
    ) as world:  # an unconfigured stack: 89 notifications/s
        device = driver(world)
        device.connect()
        try:
            assert wait_until(
                lambda: device.counters().get("myo_forearm_emg_low_rate_seconds", 0) >= 1, 6.0
            )
        finally:
            device.disconnect()
    assert (
        "EMG at" in caplog.text
        and "below 190 Hz for a second (connection interval 45 ms)" in caplog.text
    )


def test_bands_are_connected_one_after_the_other():
    with World() as world:
        device = driver(world)
        device.connect()
        try:
            assert world.sim.radio.connect_log == [UPPER_ADDRESS, FOREARM_ADDRESS]
            assert world.sim.radio.counts["refused_in_progress"] == 0
        finally:
            device.disconnect()

        # the radio refuses overlapping connects as BlueZ does: what the driver avoids
        async def both_at_once():
            host, port = parse_endpoint(world.sim.endpoint)
            links = [
                LocalTransport(host, port, address, lambda: None)
                for address in (UPPER_ADDRESS, FOREARM_ADDRESS)
            ]
            results = await asyncio.gather(
                *(link.connect() for link in links), return_exceptions=True
            )
            for link in links:
                await link.disconnect()
            return results

        results = asyncio.run(both_at_once())
        assert any(isinstance(r, LinkError) and "InProgress" in str(r) for r in results)


def test_a_dropped_band_is_reconnected_and_streams_again():
    with World() as world:
        device = driver(world)
        device.connect()
        try:
            world.sim.radio.drop(FOREARM_ADDRESS)
            assert wait_until(
                lambda: (
                    device.counters().get("myo_forearm_reconnects", 0) == 1
                    and device.counters()["myo_forearm_connected"] == 1
                )
            )
            device.read()
            _, emg = drain(device, 0.5)
            assert emg  # reconfigured: EMG flows again
            assert world.sim.radio.counts["refused_in_progress"] == 0
        finally:
            device.disconnect()


def test_battery_notifications_update_the_level():
    with World() as world:
        device = driver(world)
        device.connect()
        try:
            assert device.counters()["myo_forearm_battery_pct"] == 71
            world.sim._battery0[Band.FOREARM] = 42  # the battery runs down
            assert wait_until(lambda: device.counters()["myo_forearm_battery_pct"] == 42)
        finally:
            device.disconnect()


def test_pre_1_0_firmware_is_refused_with_a_clear_error():
    with World(BandsParams(firmware=(0, 9, 1, 1))) as world:
        device = driver(world)
        with pytest.raises(
            FirmwareError, match=r"upper band .*firmware 0\.9\.1 is older than 1\.0.*Myo Connect"
        ):
            device.connect()
        found = asyncio.run(scan_myos(world.radio, 0.2))
    assert [b.firmware.major for b in found] == [0, 0] and all(
        "older than 1.0" in b.error for b in found
    )


def test_scan_lists_myos_with_rssi_battery_and_firmware():
    with World() as world:
        result = CliRunner().invoke(
            app, ["bands", "scan", "--radio", world.sim.endpoint, "--timeout", "0.2", "--json"]
        )
    assert result.exit_code == 0, result.output
    import json

    found = json.loads(result.stdout)
    assert [(b["address"], b["rssi_dbm"], b["battery_pct"], b["firmware"]) for b in found] == [
        (UPPER_ADDRESS, -58, 87, "1.5.1970"),
        (FOREARM_ADDRESS, -64, 71, "1.5.1970"),
    ]  # strongest first
    assert all(b["name"] == "Myo" for b in found)


def test_identify_vibrates_and_sets_the_leds():
    with World() as world:
        result = CliRunner().invoke(
            app, ["bands", "identify", "--upper", FOREARM_ADDRESS, "--radio", world.sim.endpoint]
        )
        assert result.exit_code == 0, result.output
        state = world.band(Band.FOREARM).state
        assert state.vibrations == [proto.Vibration.MEDIUM] and state.leds == (
            (0, 0, 255),
            (0, 0, 255),
        )
        assert world.band(Band.UPPER).state.vibrations == []
        assert state.sleep_mode == proto.SleepMode.NORMAL


def test_assign_finds_the_shaken_band_and_saves_the_pair(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))
    with World(BandsParams(shake=True)) as world:
        result = CliRunner().invoke(
            app, ["bands", "assign", "--radio", world.sim.endpoint, "--watch", "4"]
        )
    assert result.exit_code == 0, result.output
    from services.ingest.devices import assignment

    saved = assignment.load()
    assert (saved.upper_address, saved.forearm_address, saved.radio) == (
        UPPER_ADDRESS,
        FOREARM_ADDRESS,
        world.sim.endpoint,
    )


def test_assign_with_the_bands_worn_swapped_assigns_by_motion(tmp_path):
    """The band with the 'upper' address sits on the forearm: the shaken one is the other."""
    with World(BandsParams(shake=True, swapped=True)) as world:
        rates = asyncio.run(rotation_rates(world.radio, [UPPER_ADDRESS, FOREARM_ADDRESS], 4.0))
    assert decide_upper(rates) == FOREARM_ADDRESS


def test_decide_upper_refuses_unclear_motion():
    with pytest.raises(ValueError, match="neither band moved"):
        decide_upper({"a": 5.0, "b": 4.0})
    with pytest.raises(ValueError, match="both bands moved"):
        decide_upper({"a": 100.0, "b": 60.0})


def test_band_commands_without_a_bluetooth_adapter_fail_clearly():
    """bleak on this machine (no adapter, no BlueZ): exit 1 with the stack's error, no traceback."""
    result = CliRunner().invoke(app, ["bands", "scan", "--timeout", "0.5"])
    assert (
        result.exit_code == 1
        and "cannot scan" in result.output
        and "Traceback" not in result.output
    )
    result = CliRunner().invoke(app, ["bands", "scan", "--radio", "tcp/127.0.0.1:1"])
    assert result.exit_code == 1 and "no local radio at tcp/127.0.0.1:1" in result.output
    result = CliRunner().invoke(app, ["bands", "scan", "--radio", "usb"])
    assert result.exit_code == 2 and "unknown radio" in result.output


def test_identify_helper_returns_the_firmware():
    with World() as world:
        firmware = asyncio.run(identify(world.radio, UPPER_ADDRESS, "forearm"))
        assert str(firmware) == "1.5.1970"
        assert world.band(Band.UPPER).state.leds == ((0, 255, 0), (0, 255, 0))


def test_up_with_the_bands_runs_the_ingest_driver_and_the_simulated_bands():
    from teleop.up import StackOptions

    specs = StackOptions(
        device="myo", sim_bands=True, radio_port=7450, calibration="me.json"
    ).specs_by_name()
    assert specs["sim"].module == "sim" and "--bands-listen" in specs["sim"].args
    assert specs["sim"].args[specs["sim"].args.index("--bands-listen") + 1] == "tcp/127.0.0.1:7450"
    ingest = specs["ingest"].args
    assert (
        ingest[:2] == ["--source", "myo"]
        and ingest[ingest.index("--radio") + 1] == "tcp/127.0.0.1:7450"
    )
    assert specs["kinematics"].args[:2] == ["--calibration", "me.json"]
    real = StackOptions(device="lsl", duration_s=None).specs_by_name()
    assert real["ingest"].args == ["--source", "lsl"] and "sim" not in real
    assert not any(a.startswith("--start-tcp") for a in real["robot"].args)


def test_up_refuses_simulated_bands_or_the_clutch_without_myo():
    for args, message in (
        (["up", "--sim-bands"], "simulated bands are Myo bands"),
        (["up", "--clutch", "double-squeeze"], "the EMG clutch reads the forearm band"),
        (["up", "--device", "usb"], "unknown device"),
    ):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 2 and message in result.output
