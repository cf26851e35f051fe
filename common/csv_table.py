"""Strict reading of the numeric CSV files the ingest service takes (recordings, wrist paths)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


class CsvFormatError(ValueError):
    """A CSV file that does not have the expected form; the message names the file and line."""


def read_time_table(path: Path, header: list[str]) -> np.ndarray:
    """(n, len(header)) floats of a CSV whose first column is a strictly increasing time.

    Checks the exact header, the field count of every line (a truncated line fails), that every
    value is a finite number, and that the file ends with a line end (a file cut off mid-write
    may end in a line that looks complete but lacks digits). Blank lines are skipped.
    """
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise CsvFormatError(f"{path}: cannot read: {exc.strerror}") from exc
    if text and not text.endswith("\n"):
        raise CsvFormatError(
            f"{path}: truncated? the last line has no line end (add one if the file is complete)"
        )
    reader = csv.reader(text.splitlines())
    found = next(reader, None)
    if found is None or [h.strip() for h in found] != header:
        raise CsvFormatError(
            f"{path}: line 1: header must be {','.join(header)}, got {','.join(found or [])!r}"
        )
    rows: list[list[float]] = []
    for line_no, row in enumerate(reader, start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise CsvFormatError(
                f"{path}: line {line_no}: expected {len(header)} "
                f"fields, got {len(row)} (truncated?)"
            )
        try:
            values = [float(v) for v in row]
        except ValueError as exc:
            raise CsvFormatError(f"{path}: line {line_no}: {exc}") from exc
        if not np.all(np.isfinite(values)):
            raise CsvFormatError(f"{path}: line {line_no}: non-finite value")
        if rows and values[0] <= rows[-1][0]:
            raise CsvFormatError(
                f"{path}: line {line_no}: {header[0]} must "
                f"increase ({values[0]} after {rows[-1][0]})"
            )
        rows.append(values)
    if not rows:
        raise CsvFormatError(f"{path}: no rows after the header")
    return np.array(rows)
