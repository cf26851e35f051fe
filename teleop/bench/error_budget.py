"""``teleop bench budget``: each error source of the
``realistic`` profile alone on top of ``ideal``.

Runs the offline chain (``teleop.bench.offline_chain``: the services' logic in simulated time,
deterministic) once per source, filter, shape and seed, with ``ideal`` plus that source's fields
at their ``realistic`` (or ``--level harsh``) values, and prints each source's S_RMSE per axis,
orientation RMSE and motion-to-motion delay, the median over the seeds and shapes run.
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from sim.profile import PROFILES, SensorProfile
from teleop.bench.offline_chain import OfflineOptions, run_offline
from teleop.bench.options import parse_seeds

#: Each error source: the profile fields it consists of (docs/tracking.md, "Error sources").
SOURCES: dict[str, tuple[str, ...]] = {
    "mount roll and tilt": ("max_mount_roll_deg", "max_mount_tilt_deg"),
    "tilt under acceleration": ("tilt_error_gain", "tilt_error_time_constant_s"),
    "tape measure": ("segment_length_error_mm",),
    "scapulohumeral rhythm": ("shoulder_rise_mm_per_deg", "shoulder_rise_spread_mm_per_deg"),
    "trunk sway": ("trunk_sway_mm",),
    "soft tissue (upper arm)": ("upper_axial_follow",),
    "pronation (forearm band)": ("pronation_rms_deg", "forearm_pronation_follow"),
    "strap slip": ("strap_slips_per_min", "strap_slip_deg"),
    "heading offset and drift": (
        "max_yaw_offset_deg",
        "yaw_drift_deg_per_min",
        "yaw_random_walk_deg_per_sqrt_min",
    ),
    "noise and quantisation": ("orientation_noise_deg", "quantise"),
    "calibration pose": ("calibration_pose_deg",),
    "hand drift": ("hand_drift_mm",),
    "tremor": ("tremor_rms_mm",),
    "Bluetooth and clocks": (
        "max_phase_ms",
        "clock_drift_ppm",
        "base_latency_ms",
        "jitter_mean_ms",
        "jitter_max_ms",
        "connection_interval_ms",
        "bunch_probability",
        "loss_probability",
    ),
}


def source_profile(source: str, level: str = "realistic") -> SensorProfile:
    """``ideal`` with ``source``'s fields at ``level``'s values."""
    fields = SOURCES[source]
    values = PROFILES[level].model_dump()
    return PROFILES["ideal"].with_changes(name=source, **{f: values[f] for f in fields})


def _run(args: tuple) -> dict:
    shape, name, profile, seed = args
    # Attribution: on a row whose world has no shoulder rise, the kinematics' shoulder model (which
    # assumes a human shoulder) is off, so the row shows its source's cost; the model's own cost on
    # a shoulder that does not move is measured apart (docs/tracking.md).
    rise = None if profile.shoulder_rise_mm_per_deg else 0.0
    return run_offline(
        OfflineOptions(
            shape=shape, filter=name, profile=profile, seed=seed, shoulder_rise_m_per_deg=rise
        )
    )["tcp"].metrics()


def run_budget(
    sources: list[str],
    filters: list[str],
    shapes: list[str],
    seeds: list[int],
    level: str,
    console: Console,
    jobs: int = 1,
) -> dict:
    """source -> filter -> per-run metrics (list over shapes × seeds)."""
    tasks = []
    for source in sources:
        profile = (
            PROFILES["ideal"]
            if source == "none"
            else PROFILES[level]
            if source == "all"
            else source_profile(source, level)
        )
        tasks += [
            (source, (shape, name, profile, seed))
            for name in filters
            for shape in shapes
            for seed in seeds
        ]
    out: dict = {}
    with ProcessPoolExecutor(jobs) as pool:
        for (source, args), metrics in zip(tasks, pool.map(_run, [a for _, a in tasks])):
            out.setdefault(source, {}).setdefault(args[1], []).append(metrics)
            console.print(
                f"  {source} / {args[1]} / {args[0]} seed {args[3]}: "
                + " ".join(f"{a.upper()} {1e3 * metrics[a]['rmse_m']:.2f}" for a in "xyz")
                + f" mm, {metrics['orientation_rmse_deg']:.2f}°, "
                f"{metrics['motion_delay_ms']:.0f} ms"
            )
    return out


def _median(runs: list[dict], key) -> float:
    return float(np.median([key(r) for r in runs]))


def _summary(runs: list[dict]) -> dict:
    return {
        **{axis: 1e3 * _median(runs, lambda r, a=axis: r[a]["rmse_m"]) for axis in "xyz"},
        "orientation_rmse_deg": _median(runs, lambda r: r["orientation_rmse_deg"]),
        "motion_delay_ms": _median(runs, lambda r: r["motion_delay_ms"]),
    }


def budget(
    filters: Annotated[str, typer.Option(help="Comma-separated sync filters.")] = "paper,best",
    shapes: Annotated[str, typer.Option(help="Comma-separated shapes.")] = "square,pentagram",
    seeds: Annotated[
        str, typer.Option(help="Seeds, e.g. 100-102 (tuning seeds are >= 100).")
    ] = "100",
    level: Annotated[
        str, typer.Option(help="Magnitudes from this profile: realistic or harsh.")
    ] = "realistic",
    source: Annotated[
        list[str],
        typer.Option(help="Only this source (repeatable); default all, plus none and all at once."),
    ] = (),
    jobs: Annotated[int, typer.Option(min=1, max=8, help="Runs in parallel processes.")] = 1,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of a table.")
    ] = False,
) -> None:
    """Per error source alone (on ideal): S_RMSE per axis [mm], orientation RMSE, motion delay."""
    if level not in ("realistic", "harsh"):
        raise typer.BadParameter("realistic or harsh", param_hint="--level")
    unknown = [s for s in source if s not in SOURCES and s not in ("none", "all")]
    if unknown:
        raise typer.BadParameter(
            f"unknown source {unknown[0]!r}; choose from {', '.join(SOURCES)}, none, all",
            param_hint="--source",
        )
    console = Console(stderr=True)
    names = source or ["none", *SOURCES, "all"]
    results = run_budget(
        names, filters.split(","), shapes.split(","), parse_seeds(seeds), level, console, jobs
    )
    summary = {
        s: {f: _summary(runs) for f, runs in by_filter.items()} for s, by_filter in results.items()
    }
    if json_out:
        print(
            json.dumps(
                {
                    "level": level,
                    "shapes": shapes.split(","),
                    "seeds": parse_seeds(seeds),
                    "median": summary,
                },
                indent=2,
            )
        )
        return
    table = Table(
        title=f"Error budget: each source alone on ideal, at {level} magnitude (median over "
        f"{shapes} × seeds {seeds}; S_RMSE mm)"
    )
    table.add_column("source")
    for f in filters.split(","):
        for col in ("X", "Y", "Z", "orient. °", "delay ms"):
            table.add_column(f"{f} {col}", justify="right")
    for s, by_filter in summary.items():
        row = [s]
        for m in by_filter.values():
            row += [
                f"{m['x']:.2f}",
                f"{m['y']:.2f}",
                f"{m['z']:.2f}",
                f"{m['orientation_rmse_deg']:.2f}",
                f"{m['motion_delay_ms']:.0f}",
            ]
        table.add_row(*row)
    Console().print(table)
