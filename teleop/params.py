"""``teleop params SERVICE``: a service's parameters (name, default, unit, description).

A table by default; ``--yaml`` (descriptions as comments) or ``--json`` prints a file to edit and
pass back with ``--params FILE`` to the service (``teleop service sync --params FILE``,
``teleop up`` passes none: each service's defaults). ``--params FILE`` here checks such a file and
shows its values beside the defaults.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from common.params import load_params, rows, to_yaml

#: Each service's parameter model, by name: ``services.<name>.params`` (imported by name, like the
#: launcher's ``services.<name>.node``: only the service asked for is loaded).
MODELS = {
    "ingest": "IngestParams",
    "emg": "EmgParams",
    "kinematics": "KinematicsParams",
    "sync": "SyncParams",
    "robot": "RobotParams",
    "viewer": "ViewerParams",
}


def model_of(service: str):
    if service not in MODELS:
        raise typer.BadParameter(
            f"unknown service {service!r}; choose from {', '.join(MODELS)}", param_hint="SERVICE"
        )
    return getattr(importlib.import_module(f"services.{service}.params"), MODELS[service])


def table(params, title: str) -> Table:
    """The parameters as a table; a value column where they differ from the defaults."""
    listed = list(rows(params))
    changed = any(r.value != r.default for r in listed)
    out = Table(title=title, title_justify="left")
    for column in ("name", *(("value",) if changed else ()), "default", "unit", "description"):
        out.add_column(column, overflow="fold")
    for r in listed:
        value = (
            ()
            if not changed
            else (json.dumps(r.value, ensure_ascii=False) if r.value != r.default else "",)
        )
        cells = (r.name, *value, json.dumps(r.default, ensure_ascii=False), r.unit, r.description)
        out.add_row(*map(Text, cells))  # Text: a "[unit]" is not rich markup
    return out


def params(
    service: Annotated[str, typer.Argument(help=f"One of: {', '.join(MODELS)}.")],
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the parameters as a JSON file for --params.")
    ] = False,
    yaml_out: Annotated[
        bool,
        typer.Option(
            "--yaml", help="Print them as a YAML file for --params, each under its description."
        ),
    ] = False,
    file: Annotated[
        Path | None,
        typer.Option(
            "--params", metavar="FILE", help="Check this parameter file and show its values."
        ),
    ] = None,
) -> None:
    """A service's parameters: name, default, unit, description; or a file to edit
    (--yaml, --json)."""
    if json_out and yaml_out:
        raise typer.BadParameter("give --json or --yaml, not both", param_hint="--json/--yaml")
    model = model_of(service)
    values = load_params(model, file)
    if json_out:
        print(values.model_dump_json(indent=2))
    elif yaml_out:
        print(to_yaml(values), end="")
    else:
        Console().print(
            table(values, f"{service}: {model.__name__}" + (f" from {file}" if file else ""))
        )
