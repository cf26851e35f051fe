"""emg service: raw sEMG frames in, GripState out (paper Sec. II-B), model switch while running.

Subscribes ``emg/raw`` (EmgFrame) and ``emg/model`` (EmgModel); publishes ``grip`` (GripState)
every hop once a model exists, stamped with the newest sample's source time. Until then it
publishes nothing, so the gripper stays open.
"""

from __future__ import annotations

import base64
import binascii
import logging
import threading
from enum import Enum
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
import zenoh

from common.cli import DEFAULT, SessionOpt
from common.counters import Counters, Growth
from common.params import load_params, param_help
from common.percentiles import PercentileWindow
from common.rate import normal_priority
from common.service import ServiceContext
from common.zenoh_args import zenoh_command
from schemas.messages import EmgFrame, EmgModel, GripState
from schemas.status import EmgStatus
from services.emg.calibration import StreamCalibrator, parse_plan
from services.emg.configs import CONFIGS, detector_config
from services.emg.decision import DECISIONS
from services.emg.laterality import for_arm, model_arm
from services.emg.model import GraspModel, ModelError, StreamSpec, dumps, load, loads, train
from services.emg.params import EmgParams
from services.emg.stream import GraspStream, sample_times_ns

log = logging.getLogger("emg")

#: State file of the model in use, so that a restarted process keeps it (ServiceContext.save_state).
MODEL_STATE = "model.skops.b64"
#: Relative deviation of a frame's sample rate from the expected one that is still accepted.
RATE_TOLERANCE = 0.01
#: The node's counters.
COUNTERS = Counters(
    fault=["dropped_*", "models_rejected"],
    link=["frames_lost"],
    count=["frames", "samples", "decisions", "models_accepted"],
)


def describe(model: GraspModel) -> str:
    m = model.metadata
    cv = m.get("cv_balanced_accuracy")
    return (
        f"window {model.features.window}, hop {model.features.hop}, {model.sample_rate_hz:g} Hz, "
        f"features {'+'.join(model.features.features)}{' (log)' if model.features.log else ''}, "
        f"decision {model.decision}, cv {'n/a' if cv is None else f'{cv:.3f}'}, trained on "
        f"{m['training']['duration_s']:.1f} s of {', '.join(m['training']['sources'][:3])}"
    )


class EmgNode:
    """Thin adapter between the bus and :class:`GraspStream`."""

    def __init__(
        self,
        ctx: ServiceContext,
        spec: StreamSpec,
        model: GraspModel | None = None,
        decision: str | None = None,
        calibrate_plan: list[tuple[str, float]] | None = None,
        config_name: str = "paper",
        arm: str = "right",
    ):
        """``arm``: the arm the band is on; a model of the other arm is mirrored to it."""
        self.ctx = ctx
        self.spec = spec
        self.arm = arm
        self.stream = GraspStream(spec.channels, decision_override=decision)
        self._config_name = config_name
        self._lock = threading.Lock()
        self._counts = dict.fromkeys(
            (
                "frames",
                "samples",
                "dropped_rate",
                "dropped_channels",
                "dropped_nonfinite",
                "dropped_stale",
                "frames_lost",
                "decisions",
                "models_accepted",
                "models_rejected",
            ),
            0,
        )
        self._last_seq: int | None = None
        self._newest: tuple[int, int] | None = None  # (source ns, seq) of the newest frame used
        self._seq = 0
        self._decide_us = PercentileWindow()  # features + inference per decision [µs]
        # Loading and saving a model (skops, a file: milliseconds) at normal priority, but not the
        # subscriptions below: zenoh starts a thread per callback there, which keeps the policy of
        # the thread that declares it (each frame's decision at normal priority waited seconds).
        with normal_priority():
            restored = self._restore_model()
            if restored is not None:  # a restarted process: the operator is no longer calibrating
                model, calibrate_plan = restored, None
            if model is not None:
                self._switch(
                    model, "this run's previous process" if restored is not None else "file"
                )
        self._calibrator = (
            StreamCalibrator(calibrate_plan, spec.sample_rate_hz, spec.channels)
            if calibrate_plan
            else None
        )
        self._grip_pub = ctx.bus.publisher(ctx.keys.grip)
        ctx.bus.subscribe(ctx.keys.emg_raw, EmgFrame, self._on_frame)
        ctx.bus.subscribe(ctx.keys.emg_model, EmgModel, self._on_model)
        ctx.add_counters(self.counters, COUNTERS)
        receiving = Growth(lambda: self._counts["frames"])
        ctx.report_status(lambda: self.status(receiving()))
        ctx.add_timing("decide", self._decide_us)
        if self.stream.model is None:
            waiting = (
                f"calibrating from the stream ({calibrate_plan})"
                if calibrate_plan
                else f"waiting for a model on {ctx.keys.emg_model}"
            )
            log.info("no model yet: %s; publishing nothing until then", waiting)

    # -- bus callbacks -----------------------------------------------------------------------
    def _on_frame(self, frame: EmgFrame, _key: str) -> None:
        samples = np.asarray(frame.samples, dtype=np.float64)
        model = self.stream.model
        rate = model.sample_rate_hz if model else self.spec.sample_rate_hz
        if samples.ndim != 2 or samples.shape[1] != self.spec.channels:
            return self._drop(
                "dropped_channels",
                f"frame has shape {samples.shape}, expected (n, {self.spec.channels})",
            )
        if not np.all(np.isfinite(samples)):
            return self._drop("dropped_nonfinite", "frame has non-finite samples")
        if abs(frame.sample_rate_hz - rate) > RATE_TOLERANCE * rate:
            return self._drop(
                "dropped_rate", f"frame at {frame.sample_rate_hz:g} Hz, expected {rate:g} Hz"
            )
        with self._lock:
            # A frame no newer than the newest one (replayed, reordered or duplicated on the way)
            # would put old samples behind new ones in the window. Frames delivered together share
            # their arrival stamp: their sequence numbers order them.
            stale = self._newest is not None and (frame.source_ts_ns, frame.seq) <= self._newest
            if not stale:
                self._newest = (frame.source_ts_ns, frame.seq)
        if stale:
            return self._drop(
                "dropped_stale", f"frame seq {frame.seq} is not newer than the newest one received"
            )
        with self._lock:
            self._counts["frames"] += 1
            self._counts["samples"] += len(samples)
            if self._last_seq is not None and frame.seq > self._last_seq + 1:
                self._counts["frames_lost"] += frame.seq - self._last_seq - 1
            self._last_seq = frame.seq
        if self._calibrator is not None and not self._calibrator.done:
            self._calibrator.push(samples)
            if self._calibrator.done:
                self.ctx.spawn("calibrate", self._train_from_stream)
        times = sample_times_ns(frame.source_ts_ns, len(samples), frame.sample_rate_hz)
        for d in self.stream.push(samples, times):
            self._decide_us.add(d.decide_ns / 1e3)
            self._grip_pub.put(
                GripState(
                    session=self.ctx.keys.session,
                    seq=self._seq,
                    source_ts_ns=d.source_ts_ns,
                    probability=min(1.0, max(0.0, d.probability)),
                    closed=d.closed,
                )
            )
            self._seq += 1
            with self._lock:
                self._counts["decisions"] += 1

    def _on_model(self, msg: EmgModel, _key: str) -> None:
        with (
            normal_priority()
        ):  # loading a model takes milliseconds: not at the zenoh threads' priority
            try:
                data = base64.b64decode(msg.skops_b64, validate=True)
                model = loads(data, expect=self.spec)
            except (binascii.Error, ModelError) as exc:
                with self._lock:
                    self._counts["models_rejected"] += 1
                log.warning(
                    "rejected model from the bus (keeping the %s): %s",
                    "current one" if self.stream.model else "gripper open",
                    exc,
                )
                return
            self._switch(model, "bus")

    # -- internals ---------------------------------------------------------------------------
    def _restore_model(self) -> GraspModel | None:
        """The model the previous process of this run was using (ServiceContext.save_state)."""
        text = self.ctx.load_state(MODEL_STATE)
        if text is None:
            return None
        try:
            return loads(base64.b64decode(text, validate=True), expect=self.spec)
        except (binascii.Error, ModelError) as exc:
            log.warning("ignored the saved model (%s)", exc)
            return None

    def _switch(self, model: GraspModel, source: str) -> None:
        """Use ``model`` (mirrored if of the other arm) from now on and save it for a restarted
        process (skops, a file: milliseconds; every caller runs it under normal_priority)."""
        if model_arm(model) != self.arm:
            log.info(
                "model of the %s arm: channels mirrored to the %s arm", model_arm(model), self.arm
            )
            model = for_arm(model, self.arm)
        try:
            self.stream.set_model(model)
        except ValueError as exc:
            with self._lock:
                self._counts["models_rejected"] += 1
            log.warning("rejected model from %s: %s", source, exc)
            return
        with self._lock:
            self._counts["models_accepted"] += 1
        self.ctx.save_state(MODEL_STATE, base64.b64encode(dumps(model)).decode())
        log.info("switched to model from %s: %s", source, describe(model))

    def _train_from_stream(self) -> None:
        with normal_priority():  # seconds of CPU: never ahead of the real-time path's threads
            segment = self._calibrator.segment()
            try:
                model = train(
                    [segment],
                    detector_config(self._config_name),
                    sources=["stream calibration"],
                    arm=self.arm,
                )
            except ModelError as exc:
                log.error(
                    "calibration from the stream failed (%s); waiting for a model on %s",
                    exc,
                    self.ctx.keys.emg_model,
                )
                return
            self._switch(model, "stream calibration")

    def _drop(self, counter: str, reason: str) -> None:
        with self._lock:
            self._counts[counter] += 1
            n = self._counts[counter]
        if n <= 5 or n % 100 == 0:
            log.warning("dropped frame #%d (%s): %s", n, counter, reason)

    def counters(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def status(self, receiving: bool) -> EmgStatus:
        """``receiving``: frames arrived since the last report."""
        if self.stream.model is None:
            return EmgStatus.CALIBRATING if self._calibrator is not None else EmgStatus.NO_MODEL
        return EmgStatus.DECIDING if receiving else EmgStatus.STALE


DecisionName = Enum("DecisionName", {d: d for d in DECISIONS}, type=str)
ConfigName = Enum("ConfigName", {c: c for c in CONFIGS}, type=str)


@zenoh_command
def main(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    model: Annotated[
        Path | None, typer.Option("--model", help="skops model file (from `teleop emg train`).")
    ] = None,
    calibrate_stream: Annotated[
        str | None,
        typer.Option(
            "--calibrate-stream",
            metavar="PLAN",
            help="Train from the start of the stream, e.g. 'rest:2.5,fist:2.0' "
            "= the first 2.5 s are rest, the next 2 s fist.",
        ),
    ] = None,
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            metavar="FILE",
            help="JSON or YAML file overriding EmgParams fields (teleop params emg).",
        ),
    ] = None,
    decision: Annotated[
        DecisionName | None, typer.Option("--decision", help=param_help(EmgParams, "decision"))
    ] = None,
    detector: Annotated[
        ConfigName | None, typer.Option("--detector", help=param_help(EmgParams, "detector"))
    ] = None,
    sample_rate: Annotated[
        float | None, typer.Option("--sample-rate", help=param_help(EmgParams, "sample_rate_hz"))
    ] = None,
    arm: Annotated[str | None, typer.Option("--arm", help=param_help(EmgParams, "arm"))] = None,
) -> None:
    """Grasp recognition: EMG frames in, gripper state (eq. 9-11) out."""
    if model is not None and calibrate_stream is not None:
        raise typer.BadParameter("give either --model or --calibrate-stream, not both")
    p = load_params(
        EmgParams,
        params,
        {"sample_rate_hz": "--sample-rate"},
        sample_rate_hz=sample_rate,
        decision=decision.value if decision else None,
        detector=detector.value if detector else None,
        arm=arm,
    )
    spec = p.spec()
    try:
        plan = parse_plan(calibrate_stream) if calibrate_stream else None
        loaded = load(model, expect=spec) if model else None
    except (ValueError, ModelError) as exc:
        raise typer.BadParameter(str(exc)) from exc
    # its zenoh threads (each frame's decision: ~0.1 ms) at the path's priority; training and model
    # loading drop to normal priority while they run (common.rate.normal_priority)
    with ServiceContext("emg", zconf, session, realtime_io=True) as ctx:
        EmgNode(ctx, spec, loaded, p.decision, plan, p.detector, p.arm)
        ctx.run_until_stopped()
