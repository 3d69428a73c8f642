"""Loop timing statistics, like PX4's perf counters and ArduPilot's PM message.

:class:`LoopTiming` records the time of each control step and keeps the count, mean,
min, max and RMS error of the period against its nominal value, and the number of late
loops (period above 1.2 nominal), and the watchdog trips (stalls of the samples).  A
bounded window of recent periods gives percentiles.

Nothing resets them: they cover the whole process, so a stall shows as one late period (the
period across it) and a watchdog trip.  Only a clock that restarts (a new simulator in
lockstep starts its time from 0) skips the one period across the restart
(:meth:`LoopTiming.skip_period`); a period that would be negative is skipped as well.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

LATE_FACTOR = 1.2


@dataclass(slots=True)
class LoopTiming:
    """Period statistics of a loop whose nominal period is ``nominal_s``."""

    nominal_s: float
    window: int = 20_000
    count: int = 0
    late_count: int = 0
    watchdog_trips: int = 0
    """Times the watchdog found the samples missing (counted by the process)."""
    min_s: float = math.inf
    max_s: float = 0.0
    _sum_s: float = 0.0
    _sum_err_sq: float = 0.0
    _last_us: int | None = None
    _recent: deque[float] = field(default_factory=deque)

    def record(self, t_us: int) -> float | None:
        """Note a loop start at ``t_us``; returns the period since the last one (s)."""
        last, self._last_us = self._last_us, t_us
        if last is None or t_us < last:  # the first loop, or the clock went back
            return None
        period = (t_us - last) * 1e-6
        self.count += 1
        self._sum_s += period
        err = period - self.nominal_s
        self._sum_err_sq += err * err
        self.min_s = min(self.min_s, period)
        self.max_s = max(self.max_s, period)
        if period > LATE_FACTOR * self.nominal_s:
            self.late_count += 1
        self._recent.append(period)
        if len(self._recent) > self.window:
            self._recent.popleft()
        return period

    def skip_period(self) -> None:
        """Do not count the period up to the next loop start (the clock restarts).

        The statistics are kept; a stall of the loop is a period like any other.
        """
        self._last_us = None

    @property
    def mean_s(self) -> float:
        """Mean period (s); NaN before two loops."""
        return self._sum_s / self.count if self.count else math.nan

    @property
    def rms_error_s(self) -> float:
        """RMS of (period - nominal) (s); NaN before two loops."""
        return math.sqrt(self._sum_err_sq / self.count) if self.count else math.nan

    def error_percentile_s(self, pct: float) -> float:
        """Percentile of |period - nominal| over the recent window (s)."""
        if not self._recent:
            return math.nan
        errs = sorted(abs(p - self.nominal_s) for p in self._recent)
        idx = min(len(errs) - 1, max(0, math.ceil(pct / 100.0 * len(errs)) - 1))
        return errs[idx]

    def summary(self) -> dict[str, float | int]:
        """The statistics as a plain dict (for logs and benchmarks)."""
        return {
            "count": self.count,
            "nominal_s": self.nominal_s,
            "mean_s": self.mean_s,
            "min_s": self.min_s if self.count else math.nan,
            "max_s": self.max_s if self.count else math.nan,
            "rms_error_s": self.rms_error_s,
            "p99_error_s": self.error_percentile_s(99.0),
            "late_count": self.late_count,
            "watchdog_trips": self.watchdog_trips,
        }
