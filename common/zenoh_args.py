"""The zenoh-python examples' session flags, shared by every service and tool.

``-m/--mode``, ``-e/--connect``, ``-l/--listen``, ``-c/--config``, ``--cfg KEY:VALUE`` and
``--no-multicast-scouting`` behave as in the zenoh-python examples, so zenoh users feel at home.
Decorate a typer command with :func:`zenoh_command` and it receives a ready ``zenoh.Config``.
"""

from __future__ import annotations

import functools
import inspect
import json
from collections.abc import Callable
from typing import Annotated

import typer
import zenoh

MODES = ("peer", "client", "router")


def build_config(
    mode: str | None = None,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    config: str | None = None,
    cfg: list[str] | None = None,
    no_multicast_scouting: bool = False,
) -> zenoh.Config:
    """A zenoh.Config from the flags, in the order of the zenoh-python examples."""
    conf = zenoh.Config.from_file(config) if config else zenoh.Config()
    if mode is not None:
        if mode not in MODES:
            raise typer.BadParameter(f"mode must be one of {', '.join(MODES)}, not {mode!r}")
        conf.insert_json5("mode", json.dumps(mode))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if no_multicast_scouting:
        conf.insert_json5("scouting/multicast/enabled", "false")
    for item in cfg or []:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise typer.BadParameter(f"--cfg takes KEY:VALUE (VALUE in JSON5), got {item!r}")
        try:
            conf.insert_json5(key, value)
        except Exception as exc:  # zenoh raises ZError with the reason
            raise typer.BadParameter(f"--cfg {item!r}: {exc}") from exc
    return conf


def client_config(endpoint: str) -> zenoh.Config:
    """Client session of a local stack: connect to one router, no multicast scouting."""
    return build_config(mode="client", connect=[endpoint], no_multicast_scouting=True)


def router_config(endpoint: str) -> zenoh.Config:
    """Router session listening on one endpoint, no multicast scouting."""
    return build_config(mode="router", listen=[endpoint], no_multicast_scouting=True)


_PARAMS = [
    inspect.Parameter(
        "mode",
        inspect.Parameter.KEYWORD_ONLY,
        default=None,
        annotation=Annotated[
            str | None,
            typer.Option(
                "--mode",
                "-m",
                help="zenoh session mode: peer, client or router.",
                rich_help_panel="Zenoh session",
            ),
        ],
    ),
    inspect.Parameter(
        "connect",
        inspect.Parameter.KEYWORD_ONLY,
        default=None,
        annotation=Annotated[
            list[str] | None,
            typer.Option(
                "--connect",
                "-e",
                metavar="ENDPOINT",
                help="Endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447.",
                rich_help_panel="Zenoh session",
            ),
        ],
    ),
    inspect.Parameter(
        "listen",
        inspect.Parameter.KEYWORD_ONLY,
        default=None,
        annotation=Annotated[
            list[str] | None,
            typer.Option(
                "--listen",
                "-l",
                metavar="ENDPOINT",
                help="Endpoint to listen on (repeatable).",
                rich_help_panel="Zenoh session",
            ),
        ],
    ),
    inspect.Parameter(
        "config",
        inspect.Parameter.KEYWORD_ONLY,
        default=None,
        annotation=Annotated[
            str | None,
            typer.Option(
                "--config",
                "-c",
                metavar="FILE",
                help="zenoh JSON5 configuration file.",
                rich_help_panel="Zenoh session",
            ),
        ],
    ),
    inspect.Parameter(
        "cfg",
        inspect.Parameter.KEYWORD_ONLY,
        default=None,
        annotation=Annotated[
            list[str] | None,
            typer.Option(
                "--cfg",
                metavar="KEY:VALUE",
                help="Configuration change, VALUE in JSON5 "
                "(repeatable), e.g. 'scouting/multicast/enabled:false'.",
                rich_help_panel="Zenoh session",
            ),
        ],
    ),
    inspect.Parameter(
        "no_multicast_scouting",
        inspect.Parameter.KEYWORD_ONLY,
        default=False,
        annotation=Annotated[
            bool,
            typer.Option(
                "--no-multicast-scouting",
                help="Disable multicast scouting.",
                rich_help_panel="Zenoh session",
            ),
        ],
    ),
]
_NAMES = [p.name for p in _PARAMS]


def zenoh_command(fn: Callable) -> Callable:
    """Add the zenoh session flags to a typer command; it receives ``zconf: zenoh.Config``."""
    # eval_str: resolve string annotations (``from __future__ import annotations``) in fn's module.
    sig = inspect.signature(fn, eval_str=True)
    own = [p for name, p in sig.parameters.items() if name != "zconf"]

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        flags = {name: kwargs.pop(name) for name in _NAMES if name in kwargs}
        kwargs["zconf"] = build_config(**flags)
        return fn(*args, **kwargs)

    del wrapper.__wrapped__  # typer must see the new signature, not the original
    wrapper.__signature__ = sig.replace(parameters=own + _PARAMS)
    wrapper.__annotations__ = {p.name: p.annotation for p in own + _PARAMS}
    return wrapper
