"""Per-stage wall-clock timing, reported in every result file's `timing_s`."""

from __future__ import annotations

import time


class StageClock:
    """`lap(name)` adds the time since the previous lap to `name` (stages run in loops add up), and keeps
    the running `total`."""

    def __init__(self) -> None:
        self._start = self._last = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = self.laps.get(name, 0.0) + now - self._last
        self.laps["total"] = now - self._start
        self._last = now
