"""Committed files written from one source of truth: write them, or ``--check`` they are current.

Used by ``python -m teleop.compose_gen`` and ``python -m deploy.zenoh.policy``; their tests call
``main(["--check"])``, so a file edited by hand, or a source changed without regenerating, fails.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def write_or_check(
    files: dict[Path, str],
    root: Path,
    command: str,
    description: str,
    argv: list[str] | None = None,
) -> int:
    """``files`` by path relative to ``root``; exit code
    1 (naming them) when ``--check`` finds one stale."""
    parser = argparse.ArgumentParser(prog=command, description=description)
    parser.add_argument("--check", action="store_true", help="Fail when a committed file differs.")
    args = parser.parse_args(argv)
    stale = []
    for rel, text in files.items():
        path = root / rel
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(str(rel))
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
    if stale:
        print(f"out of date (run {command}): " + ", ".join(stale), file=sys.stderr)
        return 1
    return 0
