"""``teleop bench clutch``: the double-squeeze clutch on the real Myo recordings.

False engages. Each session (``0.txt`` rest, then ``7.txt`` alternating rest and fist blocks of
5 s, as recorded) runs through a fresh ``EmgClutch``; every detection is a false engage, counted
against the block (rest or fist) it falls in, per minute of that block type.

Detection rate. No recording holds a double squeeze, so each is made from the person's own
recorded activity: into their rest recording (``0.txt``), every 6 s, two excerpts of their fist
blocks (the middle of a block, 0.15-0.30 s each, 0.10-0.25 s apart, so the onsets lie within
0.55 s), cross-faded over 20 ms. A double squeeze is detected when the clutch fires within 1 s
after its second excerpt ends; any other detection in those recordings is a false engage too.
The excerpts are as strong as the person's recorded fist, which for some is barely above their
rest: a deliberate squeeze is usually harder, so this rate is a lower bound on that account, and
splicing makes onsets sharper than a real hand's, an upper bound on that one.

Development and evaluation participants: the parameters (``ClutchParams`` defaults) were tuned on
the development participants only (``--tune`` repeats the grid search); the figures that count are
the evaluation participants'.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from common.myo_readings import find_sessions, load_session
from services.ingest import ClutchParams, EmgClutch
from teleop.emg.splits import DEVELOPMENT_PARTICIPANTS

#: Development participants (for tuning): every other participant in sorted order, starting with
#: the first, until the emg branch's ``teleop/emg/splits.py`` declares the split.
RATE_HZ = 200.0
INSERT_EVERY_S = 6.0
DETECT_WITHIN_S = 1.0
FADE_S = 0.02
#: --tune: the grid searched on the development participants.
TUNE_GRID = {"on_ratio": (3.0, 4.0, 5.0), "off_ratio": (1.5, 2.0)}


@dataclass
class Figures:
    rest_min: float = 0.0
    fist_min: float = 0.0
    false_rest: int = 0
    false_fist: int = 0
    inserted: int = 0
    detected: int = 0
    false_synthetic: int = 0
    latency_s: list | None = None

    def add(self, other: Figures) -> None:
        for name in (
            "rest_min",
            "fist_min",
            "false_rest",
            "false_fist",
            "inserted",
            "detected",
            "false_synthetic",
        ):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.latency_s = (self.latency_s or []) + (other.latency_s or [])

    def summary(self) -> dict:
        lat = np.asarray(self.latency_s or [np.nan])
        return {
            "rest_minutes": round(self.rest_min, 2),
            "fist_minutes": round(self.fist_min, 2),
            "false_engages_rest": self.false_rest,
            "false_engages_fist": self.false_fist,
            "false_per_min_rest": round(self.false_rest / self.rest_min, 3)
            if self.rest_min
            else None,
            "false_per_min_fist": round(self.false_fist / self.fist_min, 3)
            if self.fist_min
            else None,
            "double_squeezes": self.inserted,
            "detected": self.detected,
            "detection_rate": round(self.detected / self.inserted, 3) if self.inserted else None,
            "false_engages_synthetic": self.false_synthetic,
            "latency_after_second_squeeze_s_median": None
            if np.isnan(lat).all()
            else round(float(np.nanmedian(lat)), 3),
        }


def _detect(params: ClutchParams, emg: np.ndarray) -> np.ndarray:
    """Sample indices at which the clutch fires, feeding it as the ingest does (2-sample frames)."""
    clutch = EmgClutch(params, RATE_HZ)
    hits = []
    for start in range(0, len(emg) - 1, 2):
        hits += clutch.update(
            emg[start : start + 2], (start + 1) * clutch.dt_ns
        )  # time 0: the first sample
    return np.asarray(hits, dtype=np.int64) // clutch.dt_ns


def _spliced(
    rest: np.ndarray, fist_blocks: list[np.ndarray], rng: np.random.Generator
) -> tuple[np.ndarray, list[int]]:
    """Rest with double squeezes made of fist excerpts;
    returns the signal and each second excerpt's end."""
    x = rest.astype(float).copy()
    ends = []
    fade = int(FADE_S * RATE_HZ)
    t = int(INSERT_EVERY_S * RATE_HZ)
    while t + int(1.5 * RATE_HZ) < len(x):
        pos = t
        for _ in range(2):
            length = int(rng.uniform(0.15, 0.30) * RATE_HZ)
            block = fist_blocks[rng.integers(len(fist_blocks))]
            mid = (
                block[int(0.5 * RATE_HZ) : -int(0.5 * RATE_HZ)]
                if len(block) > RATE_HZ + length
                else block
            )
            s0 = rng.integers(0, max(1, len(mid) - length))
            piece = mid[s0 : s0 + length].astype(float)
            w = np.ones(len(piece))
            w[:fade], w[-fade:] = np.linspace(0, 1, fade), np.linspace(1, 0, fade)
            x[pos : pos + len(piece)] = (
                x[pos : pos + len(piece)] * (1 - w[:, None]) + piece * w[:, None]
            )
            pos += len(piece)
            end = pos
            pos += int(rng.uniform(0.10, 0.25) * RATE_HZ)
        ends.append(end)
        t += int(INSERT_EVERY_S * RATE_HZ)
    return np.round(x).astype(np.int16), ends


def _blocks(mask: np.ndarray) -> list[slice]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return [slice(a, b) for a, b in zip(edges[::2], edges[1::2])]


def session_figures(params: ClutchParams, folder: Path, seed: int = 0) -> Figures:
    session = load_session(folder)
    rest_seg, fist_seg = session.segments
    emg = np.concatenate([rest_seg.emg, fist_seg.emg])
    fist = np.concatenate([np.zeros(len(rest_seg.emg), bool), fist_seg.grip])
    f = Figures(
        rest_min=float((~fist).sum()) / RATE_HZ / 60, fist_min=float(fist.sum()) / RATE_HZ / 60
    )
    hits = _detect(params, emg)
    f.false_fist = int(fist[hits].sum()) if len(hits) else 0
    f.false_rest = len(hits) - f.false_fist
    blocks = [fist_seg.emg[s] for s in _blocks(fist_seg.grip)]
    if blocks:
        rng = np.random.default_rng(
            [
                seed,
                int(session.participant) if session.participant.isdigit() else 0,
                int(session.session) if str(session.session).isdigit() else 0,
            ]
        )
        spliced, ends = _spliced(rest_seg.emg, blocks, rng)
        hits = _detect(params, spliced)
        f.inserted = len(ends)
        matched = set()
        f.latency_s = []
        for end in ends:
            ok = hits[(hits >= end) & (hits <= end + DETECT_WITHIN_S * RATE_HZ)]
            if len(ok):
                f.detected += 1
                matched.add(int(ok[0]))
                f.latency_s.append((ok[0] - end) / RATE_HZ)
        f.false_synthetic = len(set(hits.tolist()) - matched)
    return f


def evaluate(params: ClutchParams, folders: list[Path]) -> Figures:
    total = Figures()
    for folder in folders:
        total.add(session_figures(params, folder))
    return total


def split(root: Path) -> tuple[list[Path], list[Path]]:
    folders = find_sessions(root)
    dev = [f for f in folders if f.name.split("-")[0] in DEVELOPMENT_PARTICIPANTS]
    return dev, [f for f in folders if f not in dev]


def tune(dev: list[Path]) -> tuple[ClutchParams, list[dict]]:
    """The grid's best on development data: no false engage, then the highest detection rate."""
    rows, best, best_key = [], ClutchParams(), None
    for values in itertools.product(*TUNE_GRID.values()):
        params = ClutchParams(**dict(zip(TUNE_GRID, values)))
        s = evaluate(params, dev).summary()
        false = s["false_engages_rest"] + s["false_engages_fist"] + s["false_engages_synthetic"]
        rows.append(
            {**dict(zip(TUNE_GRID, values)), "false": false, "detection_rate": s["detection_rate"]}
        )
        key = (false == 0, s["detection_rate"] or 0.0)
        if best_key is None or key > best_key:
            best, best_key = params, key
    return best, rows


def clutch(
    data: Annotated[Path, typer.Option(help="The myo-readings right_hand folder.")] = Path(
        "../shared/data/emg/myo-readings/right_hand"
    ),
    tune_grid: Annotated[
        bool, typer.Option("--tune", help="Search TUNE_GRID on the development participants first.")
    ] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """False engages per minute (rest and fist blocks) and
    detection rate of the double-squeeze clutch."""
    if not data.is_dir():
        raise typer.BadParameter(f"{data} is not a directory", param_hint="--data")
    dev, test = split(data)
    params = ClutchParams()
    grid = None
    if tune_grid:
        params, grid = tune(dev)
    out = {
        "params": params.model_dump(),
        "development": evaluate(params, dev).summary(),
        "evaluation": evaluate(params, test).summary(),
        "development_participants": sorted(DEVELOPMENT_PARTICIPANTS),
        "sessions": {"development": len(dev), "evaluation": len(test)},
    }
    if grid is not None:
        out["grid"] = grid
    if json_out:
        print(json.dumps(out, indent=2))
        return
    table = Table(
        title="Double-squeeze clutch on the myo-readings recordings (tuned on development only)"
    )
    table.add_column("figure")
    for name in ("development", "evaluation"):
        table.add_column(f"{name} ({out['sessions'][name]} sessions)", justify="right")
    for key in out["development"]:
        table.add_row(key, *(str(out[name][key]) for name in ("development", "evaluation")))
    Console().print(table)
