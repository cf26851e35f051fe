"""Small helpers for the command lines of services and tools."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

import typer

from schemas.keys import DEFAULT_SESSION

#: ``--session``: every service and tool takes it; keys live under teleop/<session>/.
SessionOpt = Annotated[
    str,
    typer.Option(
        "--session", "-s", help="Teleoperation session id (keys under teleop/<session>/)."
    ),
]
DEFAULT = DEFAULT_SESSION


def parse_impair(text: str | None):
    """``--impair loss=P,burst=MS,delay=MS,jitter=MS,dup=P,reorder=P`` -> Impairment (or None)."""
    if not text:
        return None
    from common.impair import Impairment

    try:
        return Impairment.parse(text)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--impair") from exc


#: ``--impair``: accepted by ``teleop up`` and every ``teleop bench``.
ImpairOpt = Annotated[
    str | None,
    typer.Option(
        "--impair",
        help="Network impairment of the sensor and increment paths: "
        "loss=P,burst=MS,delay=MS,jitter=MS,dup=P,reorder=P (any subset), e.g. loss=0.05,delay=20.",
    ),
]

#: ``--poll-idle``: accepted by ``teleop up`` and ``teleop bench latency`` (teleop.idle_poll).
PollIdleOpt = Annotated[
    bool,
    typer.Option(
        "--poll-idle",
        help="Keep the CPUs from idling while the stack runs (one SCHED_IDLE poller per CPU, "
        "PM QoS latency 0 where permitted): steadier 1 kHz loops, at the cost of the "
        "machine showing 100 % busy.",
    ),
]

#: ``--backend`` / ``--robot-ip``: the robot's arm, for ``teleop up`` and the benches
#: (the robot service has its own).
BackendOpt = Annotated[
    str,
    typer.Option(
        "--backend",
        help="The robot's arm: mujoco (the simulated Panda), or franka (a Franka over libfranka at "
        "--robot-ip, else a franky-sim FR3 started per session on a loopback address).",
    ),
]
RobotIpOpt = Annotated[
    str | None,
    typer.Option(
        "--robot-ip", metavar="HOST", help="FCI address of the Franka arm (--backend franka)."
    ),
]


def single_command_app(fn: Callable, name: str | None = None) -> typer.Typer:
    """A typer app with one command, for ``python -m services.<name>``."""
    app = typer.Typer(
        add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None, name=name
    )
    app.command(name=name)(fn)
    return app
