"""``teleop lsl-outlet``: a session's band IMU and EMG streams as Lab Streaming Layer outlets.

Subscribes to ``imu/upper``, ``imu/forearm`` and ``emg/raw`` and pushes every sample, with its
source timestamp converted to the LSL clock, into the streams of ``services.ingest.devices.lsl``
(``<prefix>-upper``, ``<prefix>-forearm``, ``<prefix>-emg``), so LabRecorder can store them in an
XDF file next to other LSL sources (eye tracker, motion capture, ...). Whatever the source is
(virtual operator, Myo bands, a replay), it runs beside the stack like any service.
"""

from __future__ import annotations

from collections import Counter
from typing import Annotated

import typer
import zenoh

from common.cli import DEFAULT, SessionOpt
from common.counters import Counters
from common.service import ServiceContext
from common.zenoh_args import zenoh_command
from schemas.messages import Band, EmgFrame, ImuSample
from services.ingest import DEFAULT_PREFIX, LslOutlets, stream_name


class LslOutletNode:
    """Pushes each band sample and EMG frame from the bus into its LSL outlet."""

    def __init__(self, ctx: ServiceContext, prefix: str = DEFAULT_PREFIX):
        self.outlets = LslOutlets(prefix, source_id=f"armband-teleop/{ctx.keys.session}")
        self.dropped: Counter[str] = Counter()
        for band in Band:
            ctx.bus.subscribe(
                ctx.keys.imu(band.value), ImuSample, lambda m, _k, b=band: self._on_imu(b, m)
            )
        ctx.bus.subscribe(
            ctx.keys.emg_raw,
            EmgFrame,
            lambda m, _k: self.outlets.push_emg(m.source_ts_ns, m.samples, m.sample_rate_hz),
        )
        ctx.add_counters(self.counters, Counters(count=["pushed_*", "wrong_band_*"]))
        ctx.log.info(
            "LSL outlets %s", ", ".join(stream_name(prefix, k) for k in ("upper", "forearm", "emg"))
        )

    def _on_imu(self, band: Band, msg: ImuSample) -> None:
        if msg.band is not band:
            self.dropped[f"wrong_band_{band.value}"] += 1
            return
        self.outlets.push_imu(band, msg.source_ts_ns, msg.quaternion)

    def counters(self) -> dict[str, int]:
        out = {f"pushed_{k}": v for k, v in self.outlets.pushed.items()}
        out.update({f"dropped_{k}": v for k, v in self.dropped.items()})
        return out


@zenoh_command
def lsl_outlet(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    prefix: Annotated[
        str,
        typer.Option(help="Stream name prefix: <prefix>-upper, <prefix>-forearm, <prefix>-emg."),
    ] = DEFAULT_PREFIX,
) -> None:
    """Offer the session's band IMU and EMG streams to the Lab Streaming Layer
    (record them with LabRecorder)."""
    with ServiceContext("lsl-outlet", zconf, session) as ctx:
        node = LslOutletNode(ctx, prefix)
        ctx.run_until_stopped()
        node.outlets.close()
