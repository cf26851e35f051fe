"""Zenoh adapter of the ingest service: runs an input device in real time and publishes its data.

Publishes ImuSample on imu/upper and imu/forearm, EmgFrame on emg/raw, and, from the virtual
operator, OperatorTruth on truth/operator and the script's Commands on cmd. The loop sleeps to
absolute deadlines (the device's next delivery time on the epoch clock, or a poll period), so
publication times do not drift however long each iteration takes.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Optional

import typer
import zenoh

from common.arm_model import DEFAULT_FOREARM_M, DEFAULT_UPPER_ARM_M, ArmModel
from common.cli import DEFAULT, SessionOpt
from common.percentiles import PercentileWindow
from common.service import ServiceContext
from common.zenoh_args import zenoh_command
from schemas.messages import ArmIncrement, Band, Command, EmgFrame, GripState, ImuSample, OperatorTruth
from services.ingest.calibration_poses import CalibrationPoseScript
from services.ingest.csv_table import CsvFormatError
from services.ingest.devices.base import Device, Reading
from services.ingest.devices.combined import CombinedDevice
from services.ingest.devices.csv_replay import CsvReplay
from services.ingest.devices.emg_csv import EmgCsvReplay
from services.ingest.devices.lsl import DEFAULT_PREFIX, LslInlet
from services.ingest.devices.myo import MyoDevice
from services.ingest.devices.virtual import VirtualOperator, make_script
from services.ingest.paths import SHAPES
from services.ingest.sensor_model import PROFILES
from services.ingest.tasks import INTERFACES, TASKS, task_device
from services.kinematics.increments import IncrementTracker

#: Wake-up period when the device cannot say when its next data is due [ns].
POLL_NS = 2_000_000
#: Longest single sleep, so a stop request is noticed promptly [ns].
MAX_SLEEP_NS = 50_000_000


class IngestNode:
    """Streams one device onto the bus until stopped, the duration ends, or the device finishes."""

    def __init__(self, ctx: ServiceContext, device: Device, duration_s: float | None = None,
                 wait_for: list[str] | None = None):
        self.ctx = ctx
        self.device = device
        self.duration_s = duration_s
        self.wait_for = wait_for or []
        keys, bus = ctx.keys, ctx.bus
        self._imu_pub = {Band.UPPER: bus.publisher(keys.imu_upper), Band.FOREARM: bus.publisher(keys.imu_forearm)}
        self._emg_pub = bus.publisher(keys.emg_raw)
        self._truth_pub = bus.publisher(keys.operator_truth)
        self._cmd_pub = bus.publisher(keys.command)
        # devices that measure the hand's pose and grip themselves (haptic): increments and grip
        self._increment_pub = bus.publisher(keys.arm_increment)
        self._grip_pub = bus.publisher(keys.grip)
        self._increments = IncrementTracker()
        self._seq = {name: 0 for name in (Band.UPPER, Band.FOREARM, "emg", "truth", "cmd", "increment", "grip")}
        self._lateness_us = PercentileWindow()
        ctx.add_counters(self.counters)
        ctx.add_timing("publish_lateness", self._lateness_us)
        ctx.spawn("stream", self._stream)

    def counters(self) -> dict[str, int]:
        out = {f"published_{getattr(k, 'value', k)}": v for k, v in self._seq.items()}
        device_counters = getattr(self.device, "counters", None)
        if device_counters is not None:
            out.update(device_counters())
        return out

    def _next_seq(self, name) -> int:
        seq = self._seq[name]
        self._seq[name] = seq + 1
        return seq

    def _stream(self) -> None:
        if not self.ctx.wait_for_services(self.wait_for):
            return
        try:
            self.device.connect()
        except ConnectionError as exc:  # a band or stream that is not there: say so, without a traceback
            self.ctx.log.error("cannot open the %s device: %s", self.device.name, exc)
            self.ctx.stop()
            return
        self.device.calibrate()
        start = time.time_ns()
        end = start + int(self.duration_s * 1e9) if self.duration_s else None
        self.ctx.log.info("streaming from the %s device%s", self.device.name,
                          f" for {self.duration_s:g} s" if end else " until stopped")
        try:
            while self.ctx.running:
                now = time.time_ns()
                due = self.device.next_due_ns()
                deadline = min(due if due is not None else now + POLL_NS, now + MAX_SLEEP_NS)
                if end is not None:
                    deadline = min(deadline, end)
                if deadline > now:
                    time.sleep((deadline - now) / 1e9)
                woke = time.time_ns()
                reading = self.device.read()
                if reading:
                    self._publish(reading)
                    self._lateness_us.add(max(0, woke - deadline) / 1e3)
                if end is not None and woke >= end:
                    self.ctx.log.info("duration of %g s reached", self.duration_s)
                    break
                if self.device.finished:
                    self.ctx.log.info("%s device finished: everything replayed", self.device.name)
                    break
        finally:
            self.device.disconnect()
            self.ctx.stop()

    def _publish(self, reading: Reading) -> None:
        session = self.ctx.keys.session
        for s in reading.imu:
            self._imu_pub[s.band].put(ImuSample(
                session=session, seq=self._next_seq(s.band), source_ts_ns=s.source_ts_ns, band=s.band,
                quaternion=tuple(s.quaternion),
                gyro_dps=None if s.gyro_dps is None else tuple(s.gyro_dps),
                accel_g=None if s.accel_g is None else tuple(s.accel_g),
            ))
        for e in reading.emg:
            self._emg_pub.put(EmgFrame(session=session, seq=self._next_seq("emg"), source_ts_ns=e.source_ts_ns,
                                       samples=e.samples.tolist(), sample_rate_hz=e.sample_rate_hz))
        for t in reading.truth:
            self._truth_pub.put(OperatorTruth(
                session=session, seq=self._next_seq("truth"), source_ts_ns=t.source_ts_ns,
                wrist_position_m=tuple(t.wrist_position_m), forearm_quaternion=tuple(t.forearm_quaternion),
                grip_intent=t.grip_intent,
            ))
        for c in reading.commands:
            self._cmd_pub.put(Command(session=session, seq=self._next_seq("cmd"), source_ts_ns=c.source_ts_ns,
                                      kind=c.kind, issuer="virtual-operator"))
            self.ctx.log.info("operator: %s", c.kind.value)
        for p in reading.poses:
            inc = self._increments.update(p.source_ts_ns, p.position_m, p.quaternion)
            seq = self._next_seq("increment")
            self._increment_pub.put(ArmIncrement(
                session=session, seq=seq, source_ts_ns=p.source_ts_ns, delta_p_m=tuple(inc.delta_p_m),
                delta_q=tuple(inc.delta_q), wrist_position_m=tuple(inc.wrist_position_m),
                forearm_quaternion=tuple(inc.forearm_quaternion), prev_seq=-1 if inc.first else seq - 1,
            ))
        for g in reading.grips:
            self._grip_pub.put(GripState(session=session, seq=self._next_seq("grip"), source_ts_ns=g.source_ts_ns,
                                         probability=float(g.closed), closed=g.closed))


SOURCES = ("virtual", "csv", "myo", "lsl")


def make_device(source: str, shape: str, path: Optional[Path], imu: Optional[Path], profile: str, seed: int,
                arm: ArmModel, emg_csv: Optional[Path] = None, upper_address: Optional[str] = None,
                forearm_address: Optional[str] = None, lsl_prefix: str = DEFAULT_PREFIX, task: Optional[str] = None,
                interface: str = "armband", scale: Optional[float] = None) -> Device:
    """The device the options ask for; ValueError (with a clear message) for bad options or files."""
    if task is not None:
        if source != "virtual":
            raise ValueError("--task needs --source virtual (the scripted operator)")
        return task_device(task, interface, arm, profile, seed, scale)
    if source == "csv":
        if imu is None and emg_csv is None:
            raise ValueError("--source csv needs --imu FILE.csv and/or --emg-csv SESSION_DIR_OR_FILE")
        replays = ([CsvReplay(imu)] if imu is not None else []) + ([EmgCsvReplay(emg_csv)] if emg_csv is not None else [])
        return replays[0] if len(replays) == 1 else CombinedDevice(replays)
    if source == "myo":
        return MyoDevice(upper_address or "", forearm_address or "")
    if source == "lsl":
        return LslInlet(lsl_prefix)
    if source != "virtual":
        raise ValueError(f"unknown source {source!r}; choose from {', '.join(SOURCES)}")
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    if shape == "calibration":
        return VirtualOperator(CalibrationPoseScript(arm), profile, seed)
    if shape not in SHAPES:
        raise ValueError(f"unknown shape {shape!r}; choose from {', '.join(SHAPES)} or calibration")
    return VirtualOperator(make_script(arm, shape, path), profile, seed)


@zenoh_command
def main(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    source: Annotated[str, typer.Option(help="virtual (the scripted operator), csv (replay --imu and/or --emg-csv), myo (two bands over Bluetooth LE) or lsl (Lab Streaming Layer inlets).")] = "virtual",
    shape: Annotated[str, typer.Option(help=f"Shape the virtual operator traces: {', '.join(SHAPES)}; or calibration (arm hanging, then forward: for teleop calibrate).")] = "square",
    path: Annotated[Optional[Path], typer.Option(help="Wrist path CSV t_s,x_m,y_m,z_m (displacement from the start) instead of a shape.")] = None,
    imu: Annotated[Optional[Path], typer.Option(help="Band quaternions CSV t_s,qu_w..qu_z,qf_w..qf_z to replay (--source csv).")] = None,
    emg_csv: Annotated[Optional[Path], typer.Option(help="Recorded EMG to replay (--source csv): a myo-readings session folder (0.txt, 7.txt) or one file of e1..e8,label lines at 200 Hz.")] = None,
    upper_address: Annotated[Optional[str], typer.Option(help="Bluetooth address of the upper-arm Myo (--source myo).")] = None,
    forearm_address: Annotated[Optional[str], typer.Option(help="Bluetooth address of the forearm Myo, which also streams EMG (--source myo).")] = None,
    lsl_prefix: Annotated[str, typer.Option(help="LSL stream names <prefix>-upper, -forearm, -emg (--source lsl).")] = DEFAULT_PREFIX,
    profile: Annotated[str, typer.Option(help=f"Sensor model of the virtual operator: {', '.join(PROFILES)}.")] = "paper",
    seed: Annotated[int, typer.Option(help="Seed of the virtual operator's random processes.")] = 0,
    upper_arm_m: Annotated[float, typer.Option(help="Upper arm length l_U [m].")] = DEFAULT_UPPER_ARM_M,
    forearm_m: Annotated[float, typer.Option(help="Forearm length l_F [m].")] = DEFAULT_FOREARM_M,
    duration: Annotated[Optional[float], typer.Option(help="Stop after this many seconds (default: until stopped).")] = None,
    wait_for: Annotated[Optional[str], typer.Option(help="Comma-separated services to wait for (liveliness) before the script starts, e.g. robot,sync,kinematics,emg.")] = None,
    task: Annotated[Optional[str], typer.Option(help=f"Perform a task instead of a shape: {', '.join(TASKS)} (the robot runs --scene of the same name and seed).")] = None,
    interface: Annotated[str, typer.Option(help=f"With --task: {' or '.join(INTERFACES)} (a virtual Omega.7-like stylus: publishes increments and grip itself).")] = "armband",
    scale: Annotated[Optional[float], typer.Option(help="With --task: the mapping scale the operator's plan assumes, as the sync's --scale (default 1 armband, 100 haptic).")] = None,
) -> None:
    """Ingest: the virtual operator, a replayed recording, Myo bands or LSL streams: band IMU, EMG and commands."""
    if duration is not None and not duration > 0:
        raise typer.BadParameter("must be positive", param_hint="--duration")
    if scale is not None and not scale > 0:
        raise typer.BadParameter("must be positive", param_hint="--scale")
    try:
        device = make_device(source, shape, path, imu, profile, seed, ArmModel(upper_arm_m, forearm_m),
                             emg_csv=emg_csv, upper_address=upper_address, forearm_address=forearm_address,
                             lsl_prefix=lsl_prefix, task=task, interface=interface, scale=scale)
    except (ValueError, CsvFormatError) as exc:
        raise typer.BadParameter(str(exc)) from exc
    with ServiceContext("ingest", zconf, session, realtime_io=True) as ctx:  # the bands: on time
        IngestNode(ctx, device, duration, wait_for=[n for n in (wait_for or "").split(",") if n])
        ctx.run_until_stopped()
