"""``teleop bench tracking``: the paper's Table I, on the real processes over zenoh."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console

from common.cli import ImpairOpt, parse_impair

from teleop.bench.plots import plot_tracking
from teleop.up import StackOptions, run_stack, tracking_table

SHAPES = ("square", "triangle", "circle", "pentagram")
#: The operator's script per run: calibration (4.5 s), move to start, engage at 6 s, the shape, a hold.
RUN_DURATION_S = 24.0


def tracking(
    shape: Annotated[str, typer.Option(help="square, triangle, circle, pentagram or all.")] = "all",
    path: Annotated[Optional[Path], typer.Option(help="Wrist path CSV (t_s,x_m,y_m,z_m) instead of shapes.")] = None,
    imu: Annotated[Optional[Path], typer.Option(help="Recorded band quaternions CSV instead of shapes.")] = None,
    filter: Annotated[str, typer.Option("--filter", help="Sync filter: paper or best.")] = "best",
    profile: Annotated[str, typer.Option(help="Sensor profile: paper or ideal.")] = "paper",
    scale: Annotated[float, typer.Option(help="Mapping scale human -> robot.")] = 1.0,
    seed: Annotated[int, typer.Option(help="Seed of the virtual operator.")] = 0,
    duration: Annotated[float, typer.Option(help="Length of each run's operator script [s].")] = RUN_DURATION_S,
    plot: Annotated[Optional[Path], typer.Option(help="Write one PNG per run into this folder.")] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    impair: ImpairOpt = None,
    log_dir: Annotated[Path, typer.Option(help="Per-process logs.")] = Path("out/bench-tracking"),
) -> None:
    """Per shape, S_RMSE and S_MAE per axis between the operator's wrist and the robot's TCP [m]."""
    if shape != "all" and shape not in SHAPES:
        raise typer.BadParameter(f"unknown shape {shape!r}; choose from {', '.join(SHAPES)} or all", param_hint="--shape")
    if path is not None or imu is not None:
        runs = {str(path or imu): dict(path=path, imu=imu)}
    else:
        runs = {s: dict(shape=s) for s in (SHAPES if shape == "all" else (shape,))}
    console = Console(stderr=True)
    results = {}
    for name, inputs in runs.items():
        console.print(f"[bold]run[/bold] {name}: filter {filter}, profile {profile}, seed {seed}")
        opts = StackOptions(session="bench", profile=profile, filter=filter, scale=scale, seed=seed,
                            duration_s=duration, log_dir=log_dir / name.replace("/", "_"),
                            impair=parse_impair(impair), **inputs)
        results[name] = run_stack(opts, console=console).result
        if plot is not None:
            png = plot_tracking(results[name], f"{name} — filter {filter}, profile {profile}",
                                plot / f"{Path(name).stem}_{filter}_{profile}.png")
            console.print(f"  plot: {png}")
    if json_out:
        print(json.dumps({"filter": filter, "profile": profile, "seed": seed, "scale": scale,
                          "shapes": {n: r.metrics() for n, r in results.items()}}, indent=2))
    else:
        Console().print(tracking_table(f"Tracking (Table I form): filter {filter}, profile {profile}", results))
