"""Zenoh adapter of the viewer: subscribe to the session's keys, log to rerun."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated
from urllib.parse import quote

import rerun as rr
import typer
import zenoh

from common.cli import DEFAULT, SessionOpt
from common.counters import Growth
from common.params import load_params, param_help
from common.service import ServiceContext
from common.zenoh_args import zenoh_command
from schemas.status import ViewerStatus
from schemas.topics import OWN_NAME
from services.viewer.layout import blueprint
from services.viewer.params import ViewerParams
from services.viewer.recorder import ViewerRecorder
from services.viewer.robot_model import RobotModel

APPLICATION_ID = "armband_teleop"


DEFAULT_WEB_PORT = 9090
DEFAULT_GRPC_PORT = 9876


def web_viewer_url(
    web_port: int = DEFAULT_WEB_PORT, grpc_port: int = DEFAULT_GRPC_PORT, host: str = "localhost"
) -> str:
    """The page to open: rerun's web viewer, told where our gRPC stream is (it does not guess)."""
    grpc_url = f"rerun+http://{host}:{grpc_port}/proxy"
    return f"http://{host}:{web_port}/?url={quote(grpc_url, safe='')}"


def open_sink(rerun_mode: str) -> str:
    """Start the rerun sink: spawn | save:FILE | serve[:WEB_PORT[:GRPC_PORT]] | connect:URL.

    Returns a description for the log."""
    bp = blueprint()
    rr.init(APPLICATION_ID, default_blueprint=bp)
    kind, _, arg = rerun_mode.partition(":")
    if kind == "spawn":
        rr.spawn(default_blueprint=bp)
        return "spawned a rerun viewer"
    if kind == "save" and arg:
        rr.save(arg, default_blueprint=bp)
        return f"saving to {arg}"
    if kind == "serve":
        web, _, grpc = arg.partition(":")
        web_port, grpc_port = int(web or DEFAULT_WEB_PORT), int(grpc or DEFAULT_GRPC_PORT)
        url = rr.serve_grpc(default_blueprint=bp, grpc_port=grpc_port)
        rr.serve_web_viewer(connect_to=url, open_browser=False, web_port=web_port)
        return f"web viewer: {web_viewer_url(web_port, grpc_port)}"
    if kind == "connect":
        rr.connect_grpc(arg or None, default_blueprint=bp)
        return f"streaming to {arg or 'the default viewer'}"
    raise typer.BadParameter(
        f"--rerun takes spawn, save:FILE, serve[:WEB_PORT[:GRPC_PORT]] or connect[:URL], "
        f"not {rerun_mode!r}"
    )


@zenoh_command
def main(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    rerun: Annotated[
        str,
        typer.Option(
            "--rerun", help="spawn, save:FILE, serve[:WEB_PORT[:GRPC_PORT]] or connect[:URL]."
        ),
    ] = "spawn",
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            metavar="FILE",
            help="JSON or YAML file overriding ViewerParams fields (teleop params viewer).",
        ),
    ] = None,
    scale: Annotated[float | None, typer.Option(help=param_help(ViewerParams, "scale"))] = None,
) -> None:
    """Log the operator's wrist, the robot's TCP, EMG, grip and latency to rerun."""
    p = load_params(ViewerParams, params, scale=scale)
    with ServiceContext("viewer", zconf, session) as ctx:
        ctx.log.info(open_sink(rerun))
        rec = ViewerRecorder(scale=p.scale)
        receiving = Growth(
            lambda: sum(v for k, v in ctx.bus.counters().items() if k.startswith("received:"))
        )
        ctx.report_status(lambda: ViewerStatus.LOGGING if receiving() else ViewerStatus.WAITING)
        ctx.bus.subscribe_registered(
            ctx.keys,
            "viewer",
            {
                "emg/raw": rec.on_emg,
                "grip": rec.on_grip,
                "arm/increment": rec.on_increment,
                "robot/target": rec.on_target,
                "truth/operator": rec.on_truth,
                "robot/state": rec.on_state,
                "task": rec.on_task,
                f"stats/{OWN_NAME}": rec.on_stats,
                "cmd": rec.on_command,
            },
        )
        robot = RobotModel()
        ctx.ready()
        while not ctx.stop_event.wait(1.0 / p.flush_hz):
            rec.flush(robot)
        rec.flush(robot)
        rr.disconnect()
