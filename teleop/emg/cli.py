"""``teleop emg``: train, evaluate, benchmark and live-calibrate the grasp detector.

Heavy imports (scikit-learn, skops) happen inside the commands, so ``teleop --help`` stays fast.
Progress goes to stderr, tables and JSON to stdout.
"""

from __future__ import annotations

import base64
import json
import math
import sys
import threading
import time
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer
import zenoh
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from common.cli import DEFAULT, SessionOpt
from common.zenoh_args import zenoh_command
from services.emg import CONFIGS, DECISIONS, detector_config
from teleop.arm_side import ArmOpt, resolve_arm
from teleop.emg.scoring import CEILING, PROTOCOLS
from teleop.emg.splits import SPLITS

emg_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode=None,
    pretty_exceptions_enable=False,
    help="Grasp recognition from forearm sEMG: train, evaluate, bench, calibrate.",
)
out = Console(width=None if sys.stdout.isatty() else 150)  # tables stay readable in logs and pipes
err = Console(stderr=True)

Protocol = Enum("Protocol", {p: p for p in PROTOCOLS + (CEILING,)}, type=str)
Decision = Enum("Decision", {d: d for d in DECISIONS}, type=str)
Detector = Enum("Detector", {d: d for d in CONFIGS}, type=str)
Split = Enum("Split", {s: s for s in SPLITS}, type=str)

DataOpt = Annotated[
    list[Path],
    typer.Option(
        "--data",
        metavar="SESSION_DIR",
        help="Session folder(s) with 0.txt and 7.txt (several may follow one --data).",
    ),
]
DetectorOpt = Annotated[
    Detector, typer.Option("--detector", help="Detector configuration (see docs/emg.md).")
]
_EXTRA = {"allow_extra_args": True}  # lets `--data A B C` take several folders, as documented
PlotOpt = Annotated[
    Path | None,
    typer.Option(
        "--plot",
        metavar="DIR",
        help="Write pictures here: scores per session, and each session over time.",
    ),
]
#: With bench --plot: timelines of this many of the lowest-scoring within-session sessions.
PLOTTED_SESSIONS = 4


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[item]}"),
        TimeElapsedColumn(),
        console=err,
        transient=True,
    )


def _load_sessions(folders: list[Path], skipped: list[dict] | None = None):
    """Load session folders; one that is not usable fails the command, or with ``skipped`` is
    listed there with its reason. Malformed lines are logged
    (WARNING, once per file) and skipped."""
    from common.myo_readings import NotASessionError, load_session

    sessions = []
    with _progress() as progress:
        task = progress.add_task("loading", total=len(folders), item="")
        for folder in folders:
            progress.update(task, item=folder.name)
            try:
                sessions.append(load_session(folder))
            except NotASessionError as exc:
                if skipped is None:
                    raise typer.BadParameter(str(exc), param_hint="--data") from exc
                skipped.append({"session": folder.name, "reason": f"not loaded: {exc}"})
            progress.advance(task)
    return sessions


def _session_dirs(ctx: typer.Context, data: list[Path]) -> list[Path]:
    extra = [Path(a) for a in ctx.args]
    unknown = [a for a in ctx.args if a.startswith("-")]
    if unknown:
        raise typer.BadParameter(f"unknown option(s) {' '.join(unknown)}")
    return list(data) + extra


def _fmt(value: float | None, spec: str) -> str:
    return (
        "-"
        if value is None or (isinstance(value, float) and math.isnan(value))
        else format(value, spec)
    )


def _summary_table(title: str, rows: list[tuple[str, str, str, dict]]) -> Table:
    """One row per run and split (dev: development participants, eval: evaluation participants)."""
    table = Table(
        title=title,
        caption="BA balanced accuracy; FCR false-close rate; FA/min false activations "
        "(closing decisions) per minute at rest, median/p90 over sessions; latency: onset "
        "latency (ms), median over sessions/p90 over onsets; unscored: blocks not "
        "scored/blocks; by prompts: sessions whose muscle envelope does not separate "
        "squeeze from rest, scored by the prompts; switches: decision toggles/label changes",
    )
    for col in (
        "protocol",
        "detector",
        "split",
        "tested",
        "med BA",
        "p10 BA",
        "med FCR",
        "FA/min",
        "latency",
        "unscored",
        "by prompts",
        "missed",
        "switches",
        "skipped",
    ):
        table.add_column(
            col,
            justify="left" if col in ("protocol", "detector", "split") else "right",
            no_wrap=True,
        )
    for protocol, name, split, s in rows:
        table.add_row(
            protocol,
            name,
            split[:4] if split == "evaluation" else split[:3],
            str(s["tested"]),
            _fmt(s["median_balanced_accuracy"], ".4f"),
            _fmt(s["p10_balanced_accuracy"], ".4f"),
            _fmt(s["median_false_close_rate"], ".4f"),
            f"{_fmt(s['false_activations_per_min'], '.2f')}/"
            f"{_fmt(s['false_activations_per_min_p90'], '.2f')}",
            f"{_fmt(s['median_onset_latency_ms'], '.0f')}/{_fmt(s['p90_onset_latency_ms'], '.0f')}",
            f"{s['unscorable_blocks']}/{s['blocks']}",
            str(s["labelled_by_prompts"]),
            f"{s['missed_onsets']}/{s['onsets']}",
            f"{s['decision_switches']}/{s['label_switches']}",
            str(len(s["skipped"])),
        )
    return table


def _sessions_table(title: str, scores) -> Table:
    table = Table(title=title)
    for col in (
        "session",
        "balanced accuracy",
        "false-close rate",
        "FA/min",
        "onset latency [ms]",
        "unscorable",
        "missed onsets",
        "switches",
    ):
        table.add_column(col, justify="left" if col == "session" else "right")
    for s in scores:
        table.add_row(
            s.session,
            _fmt(s.balanced_accuracy, ".4f"),
            _fmt(s.false_close_rate, ".4f"),
            _fmt(s.false_activations_per_min, ".2f"),
            _fmt(s.onset_latency_ms, ".1f"),
            f"{s.unscorable_blocks}/{s.blocks}",
            f"{s.missed_onsets}/{s.onsets}",
            f"{s.decision_switches}/{s.label_switches}",
        )
    return table


@emg_app.command(context_settings=_EXTRA)
def train(
    ctx: typer.Context,
    data: DataOpt,
    out_path: Annotated[
        Path, typer.Option("--out", metavar="MODEL", help="Where to write the skops model.")
    ],
    calibration_fraction: Annotated[
        float,
        typer.Option(
            "--calibration-fraction",
            min=0.01,
            max=1.0,
            help="Train on the first F (time order) of every file.",
        ),
    ] = 1.0,
    detector: DetectorOpt = Detector("paper"),
) -> None:
    """Train a grasp model on labelled session folders and save it with skops."""
    from services.emg import ModelError, save
    from services.emg import train as fit

    sessions = _load_sessions(_session_dirs(ctx, data))
    segments = [
        seg
        for s in sessions
        for seg in (s.split(calibration_fraction)[0] if calibration_fraction < 1 else s.segments)
    ]
    try:
        with err.status("training"):
            model = fit(
                segments, detector_config(detector.value), sources=[s.name for s in sessions]
            )
    except ModelError as exc:
        raise typer.BadParameter(str(exc), param_hint="--data") from exc
    save(model, out_path)
    m = model.metadata
    cv = m["cv_balanced_accuracy"]
    out.print(
        f"model: {out_path} ({detector.value}: window {m['window']}, hop {m['hop']}, "
        f"{m['sample_rate_hz']:g} Hz, {len(m['feature_names'])} features, decision {m['decision']})"
    )
    out.print(
        f"trained on {m['training']['duration_s']:.1f} s of {len(sessions)} "
        f"session(s): {m['training']['windows']['rest']} rest + "
        f"{m['training']['windows']['fist']} fist windows; cross-validated "
        f"balanced accuracy {_fmt(cv, '.4f')} ({m['cv_folds']} block folds)"
    )


@emg_app.command(context_settings=_EXTRA)
def evaluate(
    ctx: typer.Context,
    model_path: Annotated[Path, typer.Option("--model", metavar="MODEL", help="skops model file.")],
    data: DataOpt,
    decision: Annotated[
        Decision | None, typer.Option("--decision", help="Override the model's decision rule.")
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables.")] = False,
    plot: PlotOpt = None,
) -> None:
    """Score a saved model on whole session folders
    (scoring as in the bench: aligned, and by the prompts)."""
    from services.emg import ModelError, StreamSpec, load
    from teleop.emg.bench import evaluate as score
    from teleop.emg.bench import summarise
    from teleop.emg.scoring import session_labels

    sessions = _load_sessions(_session_dirs(ctx, data))
    try:
        model = load(
            model_path, expect=StreamSpec(sample_rate_hz=sessions[0].segments[0].sample_rate_hz)
        )
    except ModelError as exc:
        raise typer.BadParameter(str(exc), param_hint="--model") from exc
    scores = []
    with _progress() as progress:
        task = progress.add_task("evaluating", total=len(sessions), item="")
        for s in sessions:
            progress.update(task, item=s.name)
            scores.append(score(model, s, decision=decision.value if decision else None))
            progress.advance(task)
    if plot:
        from teleop.emg.plots import plot_timeline

        plot.mkdir(parents=True, exist_ok=True)
        for s in sessions:
            path = plot_timeline(
                f"{model_path.name} on {s.name}",
                list(s.segments),
                model,
                plot / f"emg_{s.name}.png",
                decision.value if decision else None,
                session_labels(list(s.segments), "aligned"),
            )
            err.print(f"plot: {path}")
    aligned, prompt = [sc["aligned"] for sc in scores], [sc["prompt"] for sc in scores]
    summary = summarise(aligned) | {
        "skipped": [],
        "prompt_aligned": summarise(prompt) | {"skipped": []},
    }
    if json_out:
        print(
            json.dumps(
                summary
                | {
                    "model": str(model_path),
                    "sessions": [
                        a.to_dict() | {"prompt_aligned": p.to_dict()}
                        for a, p in zip(aligned, prompt)
                    ],
                },
                indent=2,
            )
        )
        return
    out.print(
        _sessions_table(
            f"{model_path.name} on {len(scores)} session(s), against the muscle", aligned
        )
    )
    out.print(
        _summary_table(
            "summary",
            [
                ("evaluate", model_path.name, "aligned", summary),
                ("evaluate", model_path.name, "prompt", summary["prompt_aligned"]),
            ],
        )
    )


@emg_app.command()
def bench(
    data: Annotated[
        Path,
        typer.Option(
            "--data", metavar="ROOT", help="Folder holding session folders (searched recursively)."
        ),
    ],
    protocol: Annotated[
        list[Protocol] | None,
        typer.Option(
            "--protocol",
            help="within-session, cross-session or recalibrated (repeatable; "
            "default all three); within-session-ceiling: diagnostic, the "
            "within-session test parts scored by a model fitted on them.",
        ),
    ] = None,
    detector: Annotated[
        list[Detector] | None,
        typer.Option(
            "--detector", help="Configuration(s) to run (repeatable; default: paper, then robust)."
        ),
    ] = None,
    calibration_fraction: Annotated[
        float,
        typer.Option(
            "--calibration-fraction",
            min=0.01,
            max=0.99,
            help="Within-session: calibrate on the first F of every file.",
        ),
    ] = 0.4,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON: one object per run (a list if several).")
    ] = False,
    split: Annotated[
        Split | None,
        typer.Option(
            "--split",
            help="Only the participants of this split (development: the one to make choices on; "
            "its figures then head the JSON). Default: both.",
        ),
    ] = None,
    plot: PlotOpt = None,
) -> None:
    """Benchmark configurations on every participant under ROOT, scored against the muscle.

    The top-level figures (and the goals) are the evaluation participants' (those outside
    teleop/emg/splits.py's development set); by_split has both, prompt_aligned the scoring by the
    prompts. A session that cannot be loaded or scored is listed in skipped with its reason.
    """
    from common.myo_readings import NotASessionError, find_sessions
    from teleop.emg.bench import run_protocol
    from teleop.emg.splits import split_of_session

    try:
        folders = find_sessions(data)
    except NotASessionError as exc:
        raise typer.BadParameter(str(exc), param_hint="--data") from exc
    splits = [split.value] if split else list(SPLITS)
    folders = [f for f in folders if split_of_session(f.name) in splits]
    not_loaded: list[dict] = []
    sessions = _load_sessions(folders, skipped=not_loaded)
    protocols = [p.value for p in protocol] if protocol else list(PROTOCOLS)
    detectors = [d.value for d in detector] if detector else list(CONFIGS)
    results = []
    with _progress() as progress:
        for prot in protocols:
            for name in detectors:
                task = progress.add_task(f"{prot} {name}", total=len(sessions), item="")
                result = run_protocol(
                    prot,
                    sessions,
                    detector_config(name),
                    name,
                    calibration_fraction,
                    progress=lambda item, t=task: progress.update(t, advance=1, item=item),
                )
                result.skipped[:0] = not_loaded
                result.headline = splits[-1]
                results.append(result)
    if plot:
        _plot_bench(plot, results, sessions, calibration_fraction)
    if json_out:
        dicts = [r.to_dict() for r in results]
        print(json.dumps(dicts[0] if len(dicts) == 1 else dicts, indent=2))
        return
    for scoring, label in (
        (
            "aligned",
            "against the muscle ("
            + ("the goals: evaluation" if "evaluation" in splits else "development only")
            + ")",
        ),
        ("prompt", "against the prompts"),
    ):
        rows = [
            (r.protocol, r.config, split, r.summary(split, scoring))
            for r in results
            for split in splits
        ]
        out.print(
            _summary_table(
                f"Grasp recognition on {len(sessions)} sessions under {data}, {label}", rows
            )
        )
    for r in results:
        for s in r.skipped:
            out.print(f"[yellow]skipped[/] {r.protocol}/{r.config} {s['session']}: {s['reason']}")


def _plot_bench(folder: Path, results: list, sessions: list, fraction: float) -> None:
    """The sorted per-session scores, and the timelines of the lowest within-session sessions."""
    from teleop.emg.bench import within_session_model
    from teleop.emg.plots import plot_scores, plot_timeline
    from teleop.emg.scoring import session_labels

    folder.mkdir(parents=True, exist_ok=True)
    err.print(f"plot: {plot_scores(results, folder / 'emg_bench_scores.png')}")
    within = [r for r in results if r.protocol == "within-session"]
    if not within:
        return
    run = within[-1]  # the last detector asked for: robust by default
    by_name = {s.name: s for s in sessions}
    for score in sorted(run.sessions(None), key=lambda s: s.balanced_accuracy)[:PLOTTED_SESSIONS]:
        session = by_name[score.session]
        model, test, parts = within_session_model(session, detector_config(run.config), fraction)
        labels = [
            lb.part(a, b)
            for lb, (a, b) in zip(session_labels(list(session.segments), "aligned"), parts)
        ]
        title = (
            f"within-session, {run.config}: {score.session} test part "
            f"(BA {score.balanced_accuracy:.3f} against the muscle)"
        )
        png = folder / f"emg_within_{score.session}.png"
        err.print(f"plot: {plot_timeline(title, test, model, png, labels=labels)}")


@emg_app.command()
@zenoh_command
def calibrate(
    zconf: zenoh.Config,
    session: SessionOpt = DEFAULT,
    out_path: Annotated[
        Path | None, typer.Option("--out", metavar="MODEL", help="Also save the model here.")
    ] = None,
    detector: DetectorOpt = Detector("paper"),
    relax_s: Annotated[float, typer.Option(min=1.0, help="Length of each relax prompt [s].")] = 5.0,
    squeeze_s: Annotated[
        float, typer.Option(min=1.0, help="Length of each squeeze prompt [s].")
    ] = 5.0,
    repeats: Annotated[int, typer.Option(min=1, help="Relax/squeeze pairs.")] = 2,
    sample_rate: Annotated[
        float, typer.Option("--sample-rate", help="Expected EMG sample rate [Hz].")
    ] = 200.0,
    min_cv: Annotated[
        float,
        typer.Option(
            "--min-cv",
            min=0.0,
            max=1.0,
            help="Hand over the model only if its cross-validated balanced accuracy reaches this.",
        ),
    ] = 0.9,
    adapt_from: Annotated[
        Path | None,
        typer.Option(
            "--adapt",
            metavar="MODEL",
            help="Adapt this model (of an earlier wearing) to the recording instead of training "
            "a new one (--detector is then the model's).",
        ),
    ] = None,
    arm: ArmOpt = None,
) -> None:
    """Record from the EMG stream while prompting relax/squeeze, train (or adapt a model),
    hand it to the emg service."""
    import numpy as np

    from common.bus import Bus
    from schemas.keys import SessionKeys
    from schemas.messages import EmgFrame, EmgModel, ServiceStats
    from services.emg import (
        ModelError,
        StreamSpec,
        adapt,
        dumps,
        for_arm,
        label_by_schedule,
        load,
        prompt_schedule,
        sample_times_ns,
        save,
    )
    from services.emg import train as fit

    arm = resolve_arm(arm)
    earlier = None
    if adapt_from is not None:
        try:
            # a model of the other arm (the shared recordings' right) is mirrored before adapting
            earlier = for_arm(load(adapt_from, expect=StreamSpec(sample_rate_hz=sample_rate)), arm)
        except ModelError as exc:
            raise typer.BadParameter(str(exc), param_hint="--adapt") from exc

    keys = SessionKeys(session)
    lock = threading.Lock()
    chunks: list[tuple[np.ndarray, np.ndarray]] = []
    accepted: list[int] = []
    first_frame = threading.Event()

    def on_frame(frame: EmgFrame, _key: str) -> None:
        if abs(frame.sample_rate_hz - sample_rate) > 0.01 * sample_rate:
            return
        samples = np.asarray(frame.samples, dtype=np.float64)
        with lock:
            chunks.append(
                (samples, sample_times_ns(frame.source_ts_ns, len(samples), frame.sample_rate_hz))
            )
        first_frame.set()

    def on_stats(stats: ServiceStats, _key: str) -> None:
        with lock:
            accepted.append(stats.counters.get("models_accepted", 0))

    with zenoh.open(zconf) as zs:
        bus = Bus(zs, "emg-calibrate")
        bus.subscribe(keys.emg_raw, EmgFrame, on_frame)
        bus.subscribe(keys.stats("emg"), ServiceStats, on_stats)
        model_pub = bus.publisher(keys.emg_model, block=True)  # a model must not be dropped
        if not first_frame.wait(5.0):
            err.print(f"[red]no EMG frames at {sample_rate:g} Hz on {keys.emg_raw} within 5 s[/]")
            raise typer.Exit(1)
        prompts = prompt_schedule(time.time_ns() + int(1e9), relax_s, squeeze_s, repeats)
        err.print("Follow the prompts: RELAX = hand loose, SQUEEZE = make a firm fist.")
        with err.status("") as status:
            while (now := time.time_ns()) < prompts[-1].end_ns:
                current = next((p for p in prompts if p.start_ns <= now < p.end_ns), None)
                if current is None:
                    status.update(f"get ready... {(prompts[0].start_ns - now) / 1e9:.1f} s")
                else:
                    word = (
                        "[bold green]RELAX[/]"
                        if current.label == "rest"
                        else "[bold red]SQUEEZE[/]"
                    )
                    status.update(f"{word}  {(current.end_ns - now) / 1e9:.1f} s")
                time.sleep(0.05)
        time.sleep(0.2)  # the last frames are still on their way
        with lock:
            samples = np.concatenate([c[0] for c in chunks])
            stamps = np.concatenate([c[1] for c in chunks])
        segment = label_by_schedule(samples, stamps, prompts, sample_rate)
        try:
            model = (
                adapt(earlier, [segment], sources=["live calibration"])
                if earlier is not None
                else fit(
                    [segment],
                    detector_config(detector.value),
                    sources=["live calibration"],
                    arm=arm,
                )
            )
            model.check_stream(StreamSpec(sample_rate_hz=sample_rate))
        except ModelError as exc:
            err.print(f"[red]calibration failed: {exc}[/]")
            raise typer.Exit(1) from exc
        cv = model.metadata["cv_balanced_accuracy"]
        how = f"adapted {adapt_from.name}" if earlier is not None else "trained"
        out.print(
            f"recorded {segment.duration_s:.1f} s, {how}; "
            f"cross-validated balanced accuracy {_fmt(cv, '.3f')}"
        )
        if cv is not None and cv < min_cv:
            err.print(
                f"[red]calibration too poor (cv {cv:.3f} < --min-cv {min_cv}): the running model "
                "is kept; try again, relaxing fully and squeezing firmly on the prompts[/]"
            )
            raise typer.Exit(1)
        if out_path:
            save(model, out_path)
            out.print(f"saved {out_path}")
        with lock:
            before = accepted[-1] if accepted else None
        model_pub.put(
            EmgModel(
                session=session,
                seq=0,
                source_ts_ns=time.time_ns(),
                skops_b64=base64.b64encode(dumps(model)).decode(),
            )
        )
        if before is None:
            err.print(
                f"[yellow]published the model on {keys.emg_model}, "
                f"but no emg service reports on {keys.stats('emg')}[/]"
            )
            return
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            with lock:
                if accepted[-1] > before:
                    out.print("the emg service switched to the new model")
                    return
            time.sleep(0.1)
        err.print(
            "[yellow]published the model, but the emg service "
            "did not report accepting it within 3 s[/]"
        )
