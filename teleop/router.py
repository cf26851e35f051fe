"""A Zenoh router in a Python process (any zenoh session can be a router; zenohd is not on PyPI)."""

from __future__ import annotations

import logging
import threading

import typer
import zenoh

from common.rate import request_realtime_io
from common.service import set_on_signals, setup_logging
from common.zenoh_args import zenoh_command

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@zenoh_command
def router(zconf: zenoh.Config) -> None:
    """Run a zenoh router until SIGINT/SIGTERM (zenohd defaults: listen on tcp/[::]:7447)."""
    setup_logging("router")
    log = logging.getLogger("router")
    zconf.insert_json5("mode", '"router"')
    stop = threading.Event()
    set_on_signals(stop, "router")
    request_realtime_io()  # its threads inherit it: it routes the 1 kHz targets
    with zenoh.open(zconf) as session:
        log.info("router %s listening on %s", session.zid(), zconf.get_json("listen/endpoints"))
        stop.wait()
    log.info("router stopped")


def main() -> None:
    app = typer.Typer(add_completion=False)
    app.command()(router)
    app()


if __name__ == "__main__":
    main()
