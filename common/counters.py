"""Declared counters: what each counter of a ServiceStats counts (fault, link quality or a count).

Whoever defines counters declares them next to them, by exact name or by ``fnmatch`` pattern for
the names made per key, band or reason (``dropped:*``, ``targets_dropped_*``), and hands the
declaration to :meth:`~common.service.ServiceContext.add_counters` with the counters. The service
publishes each counter's kind in ``ServiceStats.counter_kinds``, so ``teleop status`` and the viewer
read what a counter means instead of guessing it from its name. A counter nobody declared is
published as a count, and its service logs a warning once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from fnmatch import fnmatchcase

from schemas.messages import CounterKind


class Counters:
    """The kinds of a component's counters, by exact name or ``fnmatch`` pattern."""

    def __init__(
        self, fault: Iterable[str] = (), link: Iterable[str] = (), count: Iterable[str] = ()
    ):
        self._exact: dict[str, CounterKind] = {}
        self._patterns: list[tuple[str, CounterKind]] = []
        for kind, names in (
            (CounterKind.FAULT, fault),
            (CounterKind.LINK, link),
            (CounterKind.COUNT, count),
        ):
            for name in names:
                if any(c in name for c in "*?["):
                    self._patterns.append((name, kind))
                else:
                    self._exact[name] = kind

    def __add__(self, other: Counters) -> Counters:
        out = Counters()
        out._exact = {**self._exact, **other._exact}
        out._patterns = self._patterns + other._patterns
        return out

    def kind(self, name: str) -> CounterKind | None:
        """The declared kind of counter ``name``; None if it is not declared."""
        kind = self._exact.get(name)
        if kind is None:
            kind = next((k for pattern, k in self._patterns if fnmatchcase(name, pattern)), None)
        return kind


def fault_counters(counters: dict[str, int], kinds: dict[str, CounterKind]) -> dict[str, int]:
    """The nonzero counters that ``kinds`` (a ServiceStats' ``counter_kinds``) declares faults."""
    return {k: v for k, v in counters.items() if v and kinds.get(k) is CounterKind.FAULT}


class Growth:
    """Whether a running total grew since the previous call: a stream's liveness for a status
    code, judged once per stats report (about a second)."""

    def __init__(self, total: Callable[[], int]):
        self._total = total
        self._last = 0

    def __call__(self) -> bool:
        total = self._total()
        grew, self._last = total > self._last, total
        return grew
