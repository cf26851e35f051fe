"""Small helpers for the command lines of services and tools."""

from __future__ import annotations

from typing import Annotated, Callable

import typer

from schemas.keys import DEFAULT_SESSION

#: ``--session``: every service and tool takes it; keys live under teleop/<session>/.
SessionOpt = Annotated[str, typer.Option("--session", "-s", help="Teleoperation session id (keys under teleop/<session>/).")]
DEFAULT = DEFAULT_SESSION


def single_command_app(fn: Callable, name: str | None = None) -> typer.Typer:
    """A typer app with one command, for ``python -m services.<name>``."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None, name=name)
    app.command(name=name)(fn)
    return app
