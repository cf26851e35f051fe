"""A container's pipeline command (``service NAME ...`` or ``sim ...``)
as the click command that runs it."""

import importlib

import typer

from common.cli import single_command_app


def pipeline_command_head(command: list[str]) -> int:
    """How many words of a container's ``teleop`` command name what it runs: 2 for ``service
    NAME``, 1 for ``sim`` (the virtual operator, in the ingest's place); 0:
    not a pipeline process."""
    return {"service": 2, "sim": 1}.get(command[0] if command else "", 0)


def pipeline_containers(compose: dict) -> dict[str, dict]:
    """The containers that run a pipeline process (a service, or the virtual operator in the
    ingest's place), not the opt-in ones of a profile."""
    return {
        name: svc
        for name, svc in compose["services"].items()
        if pipeline_command_head(svc.get("command", [])) and not svc.get("profiles")
    }


def parse_pipeline_command(command: list[str]):
    """The click context of ``command`` parsed by the real CLI (raises on unknown options)."""
    head = pipeline_command_head(command)
    module = f"services.{command[1]}.node" if head == 2 else "sim.node"
    click_cmd = typer.main.get_command(single_command_app(importlib.import_module(module).main))
    return click_cmd.make_context(" ".join(command[:head]), list(command[head:]))
