"""``teleop up``: the whole stack on this host, the virtual operator driving it."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from common.bus import Bus
from teleop.stack import ServiceSpec, Stack
from teleop.tracking import AXES, TrackingResult, TrackRecorder

log = logging.getLogger("up")

#: Services that must be alive before the operator starts, in start order.
PIPELINE = ("robot", "sync", "kinematics", "emg")
#: The virtual operator's calibration phase that the emg service trains from (see services.ingest).
DEMO_EMG_CALIBRATION = "rest:2.5,fist:2.0"


@dataclass
class StackOptions:
    """What to run: the operator's input, the pipeline's choices, and where output goes."""

    session: str = "demo"
    shape: str = "square"
    path: Path | None = None  # wrist path CSV for the virtual operator
    imu: Path | None = None  # recorded band quaternions CSV, replayed instead
    profile: str = "paper"
    filter: str = "best"
    scale: float = 1.0
    seed: int = 0
    duration_s: float = 20.0
    rerun: str = "none"  # spawn | save:FILE | serve | none
    emg_model: Path | None = None
    port: int = 0
    log_dir: Path | None = Path("out/logs")

    def specs(self) -> list[ServiceSpec]:
        ingest = ["--profile", self.profile, "--seed", str(self.seed),
                  "--duration", f"{self.duration_s:g}"]
        if self.imu is not None:
            ingest += ["--source", "csv", "--imu", str(self.imu)]
        elif self.path is not None:
            ingest += ["--path", str(self.path)]
        else:
            ingest += ["--shape", self.shape]
        emg = ["--model", str(self.emg_model)] if self.emg_model else ["--calibrate-stream", DEMO_EMG_CALIBRATION]
        specs = [
            ServiceSpec("robot"),
            ServiceSpec("sync", ["--filter", self.filter, "--scale", f"{self.scale:g}"]),
            ServiceSpec("kinematics"),
            ServiceSpec("emg", emg),
        ]
        if self.rerun != "none":
            specs.append(ServiceSpec("viewer", ["--rerun", self.rerun, "--scale", f"{self.scale:g}"]))
        specs.append(ServiceSpec("ingest", ingest, restart=False))
        return specs


def run_stack(opts: StackOptions, console: Console | None = None) -> tuple[TrackingResult, Stack]:
    """Run every service as a process over a local router until the operator's script ends."""
    console = console or Console(stderr=True)
    specs = opts.specs()
    with Stack(opts.session, port=opts.port, log_dir=opts.log_dir) as stack:
        bus = Bus(stack.session, "up")
        recorder = TrackRecorder(bus, stack.keys)
        pipeline = [s for s in specs if s.name != "ingest"]
        with console.status(f"starting {', '.join(s.name for s in pipeline)} (router {stack.endpoint})"):
            for spec in pipeline:
                stack.start(spec)
            stack.wait_alive([s.name for s in pipeline])
        stack.start(specs[-1])
        start = time.monotonic()
        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TimeRemainingColumn(),
                      console=console, transient=True) as progress:
            task = progress.add_task(f"operator: {opts.imu or opts.path or opts.shape}", total=opts.duration_s)
            while (code := stack.wait_exit("ingest", timeout_s=0.25)) is None:
                stack.watch_once()
                progress.update(task, completed=min(opts.duration_s, time.monotonic() - start))
        if code != 0:
            raise RuntimeError(f"the operator (ingest) exited with code {code}; see {opts.log_dir}/ingest.log")
        time.sleep(0.3)  # let the last robot states arrive
        result = recorder.result(scale=opts.scale)
    return result, stack


def tracking_table(title: str, results: dict[str, TrackingResult]) -> Table:
    """Table I's form: per shape, S_RMSE and S_MAE per axis [m]."""
    table = Table(title=title)
    table.add_column("axis")
    for name in results:
        table.add_column(f"{name} S_RMSE [m]", justify="right")
        table.add_column(f"{name} S_MAE [m]", justify="right")
    for axis in AXES:
        row = [axis.upper()]
        for res in results.values():
            m = res.metrics()[axis]
            row += [f"{m['rmse_m']:.4f}", f"{m['mae_m']:.4f}"]
        table.add_row(*row)
    return table
