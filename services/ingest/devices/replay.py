"""What every recording replay shares: events at fixed offsets from connect, delivered when due."""

from __future__ import annotations

import time
from abc import abstractmethod
from collections.abc import Callable

from common.device import Device, Reading


class ScheduledReplay(Device):
    """A finite sequence of events; event i is due at connect time + ``_offset_ns(i)`` and is put
    into the reading of the first :meth:`read` at or after that instant, stamped with it."""

    def __init__(self, clock: Callable[[], int] = time.time_ns):
        super().__init__()
        self._clock = clock
        self._next = 0
        self.t0_ns = 0

    @abstractmethod
    def __len__(self) -> int:
        """Number of events."""

    @abstractmethod
    def _offset_ns(self, i: int) -> int:
        """When event i is due, from connect [ns] (non-decreasing in i)."""

    @abstractmethod
    def _deliver(self, reading: Reading, i: int, ts_ns: int) -> None:
        """Put event i, stamped ``ts_ns`` (epoch ns), into ``reading``."""

    def _due_ns(self, i: int) -> int:
        return self.t0_ns + self._offset_ns(i)

    def connect(self) -> None:
        self.t0_ns = self._clock()
        self._next = 0
        self.is_connected = True

    def read(self) -> Reading:
        now = self._clock()
        reading = Reading()
        while self._next < len(self) and (ts := self._due_ns(self._next)) <= now:
            self._deliver(reading, self._next, ts)
            self._next += 1
        return reading

    def next_due_ns(self) -> int | None:
        return self._due_ns(self._next) if self._next < len(self) else None

    def disconnect(self) -> None:
        self.is_connected = False

    @property
    def finished(self) -> bool:
        return self._next >= len(self)
