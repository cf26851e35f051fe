"""Loader for the Myo rest/fist recordings (``myo-readings`` layout), shared by the emg service's
tools and the ingest service's EMG replay.

A *session folder* (``right_hand/<participant>-<session>/``, whatever the participant's name looks
like) holds ``0.txt`` (rest, label 0) and ``7.txt`` (labels alternating 0 rest / 7 fist every
~5 s). One line per sample at about 200 Hz: ``e1,...,e8,label`` with raw Myo counts in
[-128, 127]. The study's participants did not all write their files alike: whitespace around the
commas (``1, 2, ...``) and CRLF or LF line ends are all accepted. Malformed lines (wrong field
count, non-integers, out-of-range values, unknown labels) are skipped, never shifted into other
columns, and reported once per file (how many, and the first).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

#: Files of a session folder, in recording (time) order, and the label each may contain.
SESSION_FILES = ("0.txt", "7.txt")
REST_LABEL = 0
FIST_LABEL = 7
CHANNELS = 8
SAMPLE_RATE_HZ = 200.0
_SESSION_DIR_RE = re.compile(r"^(?P<participant>.+)-(?P<session>[^-]+)$")


def samples_since_change(labels: np.ndarray) -> np.ndarray:
    """For each sample, how many samples ago the label last changed (0 at a change).

    Before the first change the count runs from a virtual change far in the past, so samples
    there count as settled.
    """
    labels = np.asarray(labels)
    n = len(labels)
    idx = np.arange(n)
    change_at = np.full(n, -(10**9), dtype=np.int64)
    changes = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    change_at[changes] = changes
    return idx - np.maximum.accumulate(change_at) if n else np.zeros(0, dtype=np.int64)


class NotASessionError(ValueError):
    """A folder that is not a usable session: missing 0.txt / 7.txt, unreadable, or a file
    without a single valid sample."""


@dataclass(frozen=True)
class MalformedLine:
    """A line the loader skipped: 1-based line number, the reason and the text."""

    path: Path
    line: int
    reason: str
    text: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.reason}: {self.text[:60]!r}"


@dataclass(frozen=True)
class Segment:
    """A contiguous stretch of EMG samples at one sample rate, with the grip label per sample.

    ``emg`` is (n, channels) raw counts (int16 to keep arithmetic exact), ``grip`` (n,) bool:
    True where the label is "fist".
    """

    name: str
    emg: np.ndarray
    grip: np.ndarray
    sample_rate_hz: float = SAMPLE_RATE_HZ
    #: Samples since the last label change at or before each sample (a large number before the
    #: first change); computed from ``grip`` unless given, and kept when the segment is split.
    since_change: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.emg.ndim != 2 or len(self.emg) != len(self.grip):
            raise ValueError(f"emg {self.emg.shape} and grip {self.grip.shape} do not match")
        if self.since_change is None:
            object.__setattr__(self, "since_change", samples_since_change(self.grip))

    def __len__(self) -> int:
        return len(self.grip)

    @property
    def duration_s(self) -> float:
        return len(self) / self.sample_rate_hz

    def split(self, fraction: float) -> tuple[Segment, Segment]:
        """The first ``fraction`` of the samples (time order) and the rest."""
        cut = int(round(len(self) * fraction))

        def part(rows: slice, tag: str) -> Segment:
            return Segment(
                f"{self.name}[{tag}]",
                self.emg[rows],
                self.grip[rows],
                self.sample_rate_hz,
                self.since_change[rows],
            )

        return part(slice(None, cut), f":{cut}"), part(slice(cut, None), f"{cut}:")


@dataclass(frozen=True)
class Session:
    """One wearing of the band: its files as segments, in time order."""

    path: Path
    participant: str
    session: str
    segments: tuple[Segment, ...]
    malformed: tuple[MalformedLine, ...] = field(default=())

    @property
    def name(self) -> str:
        return f"{self.participant}-{self.session}"

    def split(self, fraction: float) -> tuple[list[Segment], list[Segment]]:
        """Calibration part (first ``fraction`` of every file) and test part (the rest)."""
        pairs = [s.split(fraction) for s in self.segments]
        return [p[0] for p in pairs], [p[1] for p in pairs]


#: A well-formed line: 9 integer fields, any blanks around the commas (range checked below).
_LINE_RE = re.compile(rf"[ \t]*-?\d{{1,3}}(?:[ \t]*,[ \t]*-?\d{{1,3}}){{{CHANNELS}}}[ \t]*")
_BLANKS = str.maketrans("", "", " \t")


def _diagnose(text: str) -> str:
    """Why a line that failed the fast pattern is malformed."""
    fields = text.split(",")
    if len(fields) != CHANNELS + 1:
        return f"{len(fields)} fields, expected {CHANNELS + 1}"
    return "non-integer field"


def session_key(name: str) -> tuple[str, int, str]:
    """Sort key of a ``<participant>-<session>`` name: participant, then session number (numeric
    where it is one), then the name."""
    m = _SESSION_DIR_RE.match(name)
    if not m:
        return (name, 0, name)
    return (m["participant"], int(m["session"]) if m["session"].isdigit() else 0, m["session"])


def load_file(
    path: Path, allowed_labels: tuple[int, ...] = (REST_LABEL, FIST_LABEL)
) -> tuple[Segment, list[MalformedLine]]:
    """Parse one recording file; returns the segment and the lines that were skipped."""
    good: list[str] = []
    numbers: list[int] = []
    bad: list[MalformedLine] = []
    # splitlines: LF, CRLF or CR; utf-8-sig: a byte-order mark is not part of the first line.
    lines = Path(path).read_text(encoding="utf-8-sig", errors="replace").splitlines()
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if not text:
            continue
        if _LINE_RE.fullmatch(text):
            good.append(text.translate(_BLANKS))
            numbers.append(number)
        else:
            bad.append(MalformedLine(path, number, _diagnose(text), text))
    data = (
        np.loadtxt(good, delimiter=",", dtype=np.int32, ndmin=2)
        if good
        else np.zeros((0, CHANNELS + 1), np.int32)
    )
    in_range = np.all((data[:, :CHANNELS] >= -128) & (data[:, :CHANNELS] <= 127), axis=1)
    known = np.isin(data[:, CHANNELS], allowed_labels)
    for i in np.flatnonzero(~(in_range & known)):
        reason = (
            "sample outside [-128, 127]"
            if not in_range[i]
            else f"unexpected label {data[i, CHANNELS]}"
        )
        bad.append(MalformedLine(path, numbers[i], reason, good[i]))
    data = data[in_range & known]
    bad.sort(key=lambda m: m.line)
    if bad:  # once per file: a file written another way would otherwise print a line per sample
        log.warning(
            "%s: skipped %d malformed line%s, the first: %s",
            path,
            len(bad),
            "s" * (len(bad) > 1),
            bad[0],
        )
    segment = Segment(
        Path(path).name, data[:, :CHANNELS].astype(np.int16), data[:, CHANNELS] == FIST_LABEL
    )
    return segment, bad


def load_session(folder: str | Path) -> Session:
    """Load a session folder (``<participant>-<session>/`` with ``0.txt`` and ``7.txt``)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise NotASessionError(f"{folder} is not a directory")
    missing = [name for name in SESSION_FILES if not (folder / name).is_file()]
    if missing:
        raise NotASessionError(
            f"{folder} is not a session folder: missing {', '.join(missing)} "
            f"(expected {' and '.join(SESSION_FILES)}; pass e.g. right_hand/10000-1)"
        )
    match = _SESSION_DIR_RE.match(folder.name)
    participant, session = (match["participant"], match["session"]) if match else (folder.name, "1")
    segments, malformed = [], []
    for name in SESSION_FILES:
        allowed = (REST_LABEL,) if name == "0.txt" else (REST_LABEL, FIST_LABEL)
        try:
            segment, bad = load_file(folder / name, allowed)
        except OSError as exc:
            raise NotASessionError(f"{folder / name}: cannot read: {exc.strerror or exc}") from exc
        if len(segment) == 0:
            why = (
                f" ({len(bad)} malformed lines, the first: {bad[0].reason}: {bad[0].text[:60]!r})"
                if bad
                else " (empty)"
            )
            raise NotASessionError(f"{folder / name} has no valid samples{why}")
        segments.append(replace(segment, name=f"{folder.name}/{name}"))
        malformed.extend(bad)
    return Session(folder, participant, session, tuple(segments), tuple(malformed))


def find_sessions(root: str | Path) -> list[Path]:
    """Every session folder under ``root`` (which may itself be one), sorted by participant,
    session."""
    root = Path(root)
    if not root.is_dir():
        raise NotASessionError(f"{root} is not a directory")
    found = [
        p.parent
        for p in root.rglob(SESSION_FILES[0])
        if all((p.parent / n).is_file() for n in SESSION_FILES)
    ]
    if not found:
        raise NotASessionError(
            f"no session folders (with {' and '.join(SESSION_FILES)}) under {root}"
        )

    return sorted(set(found), key=lambda p: (*session_key(p.name), str(p)))
