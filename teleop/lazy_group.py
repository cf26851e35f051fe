"""A typer group whose commands are imported only when used.

The benchmarks pull in matplotlib and most of scipy: importing all of them made every ``teleop``
command start seconds late (over 20 s on a loaded host). Listing the commands (``teleop --help``)
still imports them all, to show their help.
"""

from __future__ import annotations

import importlib

import typer
from typer.core import TyperGroup


def lazy_group(commands: dict[str, str]) -> type[TyperGroup]:
    """A ``TyperGroup`` class adding ``commands`` (name -> ``"module:attribute"``, a function or a
    ``typer.Typer``), each imported on first use, to the commands registered on the app."""

    class LazyGroup(TyperGroup):
        def list_commands(self, ctx: typer.Context) -> list[str]:
            return [
                *super().list_commands(ctx),
                *(name for name in commands if name not in self.commands),
            ]

        def get_command(self, ctx: typer.Context, name: str) -> typer.core.TyperCommand | None:
            if name in commands and name not in self.commands:
                self.add_command(_load(commands[name]), name)
            return super().get_command(ctx, name)

    return LazyGroup


def _load(target: str) -> typer.core.TyperCommand:
    module, attribute = target.split(":")
    obj = getattr(importlib.import_module(module), attribute)
    if isinstance(obj, typer.Typer):
        return typer.main.get_group(obj)
    single = typer.Typer(add_completion=False, rich_markup_mode=None)
    single.command()(obj)
    return typer.main.get_command(single)
