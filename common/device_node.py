"""The loop that streams an input device onto the bus in real time (ingest's and sim's).

Publishes a :class:`~common.device.Reading` as ImuSample on imu/upper and imu/forearm, EmgFrame
on emg/raw, OperatorTruth on truth/operator, Commands on cmd, and, from a device that measures the
hand's pose and grip itself (a haptic stylus), ArmIncrement on arm/increment and GripState on
grip. The ingest service runs it over real devices (Myo bands, LSL inlets, recordings); ``sim``
runs it over the simulated ones, in a process of its own. The loop sleeps to absolute deadlines
(the device's next delivery time on the epoch clock, or a poll period), so publication times do
not drift however long each iteration takes.
"""

from __future__ import annotations

import time
from typing import Annotated

import typer
import zenoh

from common.counters import Counters
from common.device import Device, Reading
from common.increments import IncrementTracker
from common.percentiles import PercentileWindow
from common.service import ServiceContext
from schemas.messages import Band, Command, EmgFrame, GripState, ImuSample, OperatorTruth
from schemas.status import IngestStatus

#: Wake-up period when the device cannot say when its next data is due [ns].
POLL_NS = 2_000_000
#: Longest single sleep, so a stop request is noticed promptly [ns].
MAX_SLEEP_NS = 50_000_000
#: The node's counters (messages published per stream); the device declares its own.
COUNTERS = Counters(count=["published_*"])


class DeviceNode:
    """Streams one device onto the bus until stopped, the duration ends, or the device finishes."""

    def __init__(
        self,
        ctx: ServiceContext,
        device: Device,
        duration_s: float | None = None,
        wait_for: list[str] | None = None,
    ):
        self.ctx = ctx
        self.device = device
        self.duration_s = duration_s
        self.wait_for = wait_for or []
        keys, bus = ctx.keys, ctx.bus
        self._imu_pub = {
            Band.UPPER: bus.publisher(keys.imu_upper),
            Band.FOREARM: bus.publisher(keys.imu_forearm),
        }
        self._emg_pub = bus.publisher(keys.emg_raw)
        self._truth_pub = bus.publisher(keys.operator_truth)
        self._cmd_pub = bus.publisher(keys.command)
        # devices that measure the hand's pose and grip themselves (haptic): increments and grip
        self._increment_pub = bus.publisher(keys.arm_increment)
        self._grip_pub = bus.publisher(keys.grip)
        self._increments = IncrementTracker()
        self._seq = {
            name: 0
            for name in (Band.UPPER, Band.FOREARM, "emg", "truth", "cmd", "increment", "grip")
        }
        self._lateness_us = PercentileWindow()
        self.status = IngestStatus.WAITING
        ctx.add_counters(self.counters, COUNTERS + device.COUNTERS)
        ctx.report_status(lambda: self.status)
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
        self.status = IngestStatus.CONNECTING
        try:
            self.device.connect()
        except (
            ConnectionError
        ) as exc:  # a band or stream that is not there: say so, without a traceback
            self.status = IngestStatus.FAILED
            self.ctx.log.error("cannot open the %s device: %s", self.device.name, exc)
            self.ctx.stop()
            return
        self.device.calibrate()
        end = (
            None  # the duration counts from the first data (simulated bands wait for their reader)
        )
        self.status = IngestStatus.STREAMING
        self.ctx.log.info(
            "streaming from the %s device%s",
            self.device.name,
            f" for {self.duration_s:g} s" if self.duration_s else " until stopped",
        )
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
                    if end is None and self.duration_s:
                        end = woke + int(self.duration_s * 1e9)
                    self._publish(reading)
                    self._lateness_us.add(max(0, woke - deadline) / 1e3)
                if end is not None and woke >= end:
                    self.ctx.log.info("duration of %g s reached", self.duration_s)
                    break
                if self.device.finished:
                    self.ctx.log.info("%s device finished: everything replayed", self.device.name)
                    break
        finally:
            self.status = IngestStatus.FINISHED
            self.device.disconnect()
            self.ctx.stop()

    def _publish(self, reading: Reading) -> None:
        session = self.ctx.keys.session
        for s in reading.imu:
            self._imu_pub[s.band].put(
                ImuSample(
                    session=session,
                    seq=self._next_seq(s.band),
                    source_ts_ns=s.source_ts_ns,
                    band=s.band,
                    quaternion=tuple(s.quaternion),
                    gyro_dps=None if s.gyro_dps is None else tuple(s.gyro_dps),
                    accel_g=None if s.accel_g is None else tuple(s.accel_g),
                )
            )
        for e in reading.emg:
            self._emg_pub.put(
                EmgFrame(
                    session=session,
                    seq=self._next_seq("emg"),
                    source_ts_ns=e.source_ts_ns,
                    samples=e.samples.tolist(),
                    sample_rate_hz=e.sample_rate_hz,
                )
            )
        for t in reading.truth:
            self._truth_pub.put(
                OperatorTruth(
                    session=session,
                    seq=self._next_seq("truth"),
                    source_ts_ns=t.source_ts_ns,
                    wrist_position_m=tuple(t.wrist_position_m),
                    forearm_quaternion=tuple(t.forearm_quaternion),
                    grip_intent=t.grip_intent,
                )
            )
        for c in reading.commands:
            self._cmd_pub.put(
                Command(
                    session=session,
                    seq=self._next_seq("cmd"),
                    source_ts_ns=c.source_ts_ns,
                    kind=c.kind,
                    issuer=c.issuer,
                )
            )
            self.ctx.log.info("%s: %s", c.issuer, c.kind.value)
        for p in reading.poses:
            inc = self._increments.update(p.source_ts_ns, p.position_m, p.quaternion)
            self._increment_pub.put(inc.message(session, self._next_seq("increment")))
        for g in reading.grips:
            self._grip_pub.put(
                GripState(
                    session=session,
                    seq=self._next_seq("grip"),
                    source_ts_ns=g.source_ts_ns,
                    probability=float(g.closed),
                    closed=g.closed,
                )
            )


DurationOpt = Annotated[
    float | None, typer.Option(help="Stop after this many seconds (default: until stopped).")
]
WaitForOpt = Annotated[
    str | None,
    typer.Option(
        help="Comma-separated services to wait for (liveliness) "
        "before the script starts, e.g. robot,sync,kinematics,emg."
    ),
]


def run_device(
    zconf: zenoh.Config,
    session: str,
    device: Device,
    duration_s: float | None,
    wait_for: str | None,
    service: str = "ingest",
) -> None:
    """Stream ``device`` as the bus's ``service``
    (``ingest``: the bands' publisher) until stopped."""
    if duration_s is not None and not duration_s > 0:
        raise typer.BadParameter("must be positive", param_hint="--duration")
    with ServiceContext(service, zconf, session, realtime_io=True) as ctx:  # the bands: on time
        DeviceNode(ctx, device, duration_s, wait_for=[n for n in (wait_for or "").split(",") if n])
        ctx.run_until_stopped()
