"""Zenoh adapter of the kinematics service: ImuSample in, ArmIncrement out (paper eq. 1-4)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Annotated

import typer
import zenoh

from common.cli import DEFAULT, SessionOpt
from common.counters import Counters, Growth
from common.increments import ArmIncrementValue
from common.params import load_params, param_help
from common.percentiles import PercentileWindow
from common.service import ServiceContext
from common.zenoh_args import zenoh_command
from schemas.messages import Band, Command, CommandKind, ImuSample
from services.kinematics import calibration_file
from services.kinematics.calibration import CalibrationResult
from services.kinematics.params import KinematicsParams
from services.kinematics.pipeline import KinematicsPipeline
from services.kinematics.status import kinematics_status

#: State file of the band offsets (see ServiceContext.save_state).
CALIBRATION_STATE = "calibration.json"
#: A sample stamped further in the future than this is unusable [ns]: it would make every later
#: sample of its band look stale.
MAX_FUTURE_NS = 1_000_000_000
#: The pipeline's counters (with its pairer's, per band) and the node's.
COUNTERS = Counters(
    fault=["dropped_*", "rezeros_refused"],
    link=["paired_interpolated", "paired_held"],
    count=[
        "paired_exact",
        "increments",
        "published",
        "calibrations",
        "calibrations_restored",
        "calibration_requests",
        "rezeros",
        "rezero_requests",
        "rezeros_ignored",
        "last_rezero_*_mdeg",
    ],
)


class KinematicsNode:
    """Feeds both bands' samples through the pipeline and publishes each increment at once."""

    def __init__(self, ctx: ServiceContext, pipeline: KinematicsPipeline):
        self.ctx = ctx
        self.pipeline = pipeline
        self._lock = threading.Lock()  # the two IMU subscriptions run on different zenoh threads
        self._dropped_wrong_band = 0
        self._dropped_future = 0
        self._seq = 0
        self._process_us = PercentileWindow()
        self._saved = self._restore_calibration()  # before the first sample can arrive
        if self._saved is None and pipeline.alignment is not None:
            ctx.log.info("band alignment from the calibration file: no start-up calibration")
        elif self._saved is None:
            ctx.log.info(
                "calibrating from the first %.2f s of samples: "
                "hold the reference pose (arm straight forward)",
                pipeline.calibration.duration_ns / 1e9,
            )
        self._pub = ctx.bus.publisher(ctx.keys.arm_increment)
        ctx.bus.subscribe(ctx.keys.imu_upper, ImuSample, lambda m, _k: self._on_imu(Band.UPPER, m))
        ctx.bus.subscribe(
            ctx.keys.imu_forearm, ImuSample, lambda m, _k: self._on_imu(Band.FOREARM, m)
        )
        ctx.bus.subscribe(ctx.keys.command, Command, self._on_command)
        ctx.add_counters(self.counters, COUNTERS)
        receiving = Growth(
            lambda: ctx.bus.received[ctx.keys.imu_upper] + ctx.bus.received[ctx.keys.imu_forearm]
        )
        ctx.report_status(lambda: kinematics_status(pipeline, receiving()))
        ctx.add_timing("process_sample", self._process_us)

    def _restore_calibration(self) -> CalibrationResult | None:
        """A restarted process keeps the run's calibration: the operator is no longer in the
        reference pose, so calibrating again would take a bent arm for a straight one."""
        text = self.ctx.load_state(CALIBRATION_STATE)
        if text is None:
            return None
        try:
            result = CalibrationResult.from_json(json.loads(text))
        except (ValueError, KeyError, TypeError) as exc:
            self.ctx.log.warning("ignored the saved calibration (%s): calibrating again", exc)
            return None
        self.pipeline.restore_calibration(result)
        yaw_u, yaw_f = result.yaw_deg
        self.ctx.log.info(
            "restored this run's calibration: yaw offset upper %.1f°, forearm %.1f°", yaw_u, yaw_f
        )
        return result

    def _on_imu(self, band: Band, msg: ImuSample) -> None:
        start = time.perf_counter_ns()
        with self._lock:
            if msg.band is not band:
                self._dropped_wrong_band += 1
                return
            if msg.source_ts_ns > time.time_ns() + MAX_FUTURE_NS:
                self._dropped_future += 1
                return
            for inc in self.pipeline.add_sample(band, msg.source_ts_ns, msg.quaternion, msg.seq):
                self._publish(inc)
            if self.pipeline.last_calibration is not self._saved:  # once per calibration
                self._saved = self.pipeline.last_calibration
                self.ctx.save_state(CALIBRATION_STATE, json.dumps(self._saved.to_json()))
        self._process_us.add((time.perf_counter_ns() - start) / 1e3)

    def _publish(self, inc: ArmIncrementValue) -> None:
        self._pub.put(inc.message(self.ctx.keys.session, self._seq))
        self._seq += 1

    def _on_command(self, msg: Command, _key: str) -> None:
        if msg.kind is CommandKind.CALIBRATE:
            with self._lock:
                self.pipeline.request_calibration()
            self.ctx.log.info("calibrate command from %s: re-estimating band offsets", msg.issuer)
        elif msg.kind is CommandKind.REZERO:
            with self._lock:
                started = self.pipeline.request_rezero()
            if started:
                self.ctx.log.info(
                    "re-zero command from %s: hold the arm straight forward", msg.issuer
                )

    def counters(self) -> dict[str, int]:
        with self._lock:
            out = self.pipeline.counters()
            out["dropped_wrong_band"] = self._dropped_wrong_band
            out["dropped_future"] = self._dropped_future
            out["published"] = self._seq
        return out


@zenoh_command
def main(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            metavar="FILE",
            help="JSON or YAML file overriding KinematicsParams fields (teleop params kinematics).",
        ),
    ] = None,
    upper_arm_m: Annotated[
        float | None, typer.Option(help=param_help(KinematicsParams, "upper_arm_m"))
    ] = None,
    forearm_m: Annotated[
        float | None, typer.Option(help=param_help(KinematicsParams, "forearm_m"))
    ] = None,
    calibration_s: Annotated[
        float | None, typer.Option(help=param_help(KinematicsParams, "calibration_s"))
    ] = None,
    pair_wait_s: Annotated[
        float | None, typer.Option(help=param_help(KinematicsParams, "pair_wait_s"))
    ] = None,
    arm: Annotated[str | None, typer.Option(help=param_help(KinematicsParams, "arm"))] = None,
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="Band calibration of `teleop calibrate` (mount and "
            "heading of each band); then no start-up calibration window."
        ),
    ] = None,
    rezero_s: Annotated[
        float | None, typer.Option(help=param_help(KinematicsParams, "rezero_s"))
    ] = None,
    shoulder_rise_m_per_deg: Annotated[
        float | None, typer.Option(help=param_help(KinematicsParams, "shoulder_rise_m_per_deg"))
    ] = None,
) -> None:
    """Kinematics: pairs the two bands' IMU samples, calibrates their offsets,
    publishes arm increments."""
    p = load_params(
        KinematicsParams,
        params,
        arm=arm,
        upper_arm_m=upper_arm_m,
        forearm_m=forearm_m,
        calibration_s=calibration_s,
        pair_wait_s=pair_wait_s,
        rezero_s=rezero_s,
        shoulder_rise_m_per_deg=shoulder_rise_m_per_deg,
    )
    try:
        alignment = (
            None if calibration is None else calibration_file.load(calibration).alignment(p.arm)
        )
        pipeline = p.pipeline(alignment)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from exc
    with ServiceContext("kinematics", zconf, session, realtime_io=True) as ctx:
        ctx.log.info("bands on the %s arm", p.arm)
        KinematicsNode(ctx, pipeline)
        ctx.run_until_stopped()
