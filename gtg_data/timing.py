"""StageTimer: wall time per named stage of one run (predict --timings, benchmarks).

A timer is passed down explicitly; `NULL_TIMER` (the default everywhere) records nothing, so timed code needs
no branches.
"""

from __future__ import annotations

import contextlib
import time


class StageTimer:
    """Accumulates seconds per stage name, in first-use order."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._t0 = time.perf_counter()

    @contextlib.contextmanager
    def stage(self, name: str):
        t = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t

    def add(self, name: str, seconds: float) -> None:
        """Record a stage timed elsewhere (e.g. interpreter start-up before the timer existed)."""
        self.seconds[name] = self.seconds.get(name, 0.0) + float(seconds)

    def elapsed(self) -> float:
        """Seconds since the timer was made."""
        return time.perf_counter() - self._t0

    def table(self, total: float | None = None) -> str:
        """One line per stage (seconds and share of `total`, default the sum of the stages); time of `total` that
        no stage covers gets its own line, so the table always adds up."""
        staged = sum(self.seconds.values())
        total = staged if total is None else float(total)
        rows = dict(self.seconds)
        if total - staged >= 0.0005:
            rows["(outside the stages)"] = total - staged
        lines = [f"{'stage':<24} {'seconds':>8} {'share':>6}"]
        for name, s in rows.items():
            lines.append(f"{name:<24} {s:8.3f} {100 * s / total if total > 0 else 0:5.1f}%")
        lines.append(f"{'total':<24} {total:8.3f}")
        return "\n".join(lines)


class _NullTimer(StageTimer):
    @contextlib.contextmanager
    def stage(self, name: str):
        yield

    def add(self, name: str, seconds: float) -> None:
        pass


NULL_TIMER = _NullTimer()
