"""A status line on a terminal while a tool runs: vehicle time, real-time factor, counts.

:class:`Progress` rewrites one line of stderr at most once per ``period_s`` of wall time,
and only when stderr is a terminal (a pipe or a file gets the tool's summary alone, as
pip and rich behave).  :class:`VehicleClock` follows the vehicle's own clock from the
``time_boot_ms`` of what it sends, simulated time in lockstep, so the line can say how
fast the vehicle's time runs against the wall clock.
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO


class VehicleClock:
    """The vehicle's time (s) and its rate against the wall clock, from ``time_boot_ms``."""

    def __init__(self) -> None:
        self.first: tuple[float, float] | None = None  # (wall s, vehicle s)
        self.last: tuple[float, float] | None = None

    def take(self, msg: Any) -> None:
        """Any message; those with ``time_boot_ms`` move the clock."""
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is None:
            return
        sample = (time.monotonic(), boot_ms / 1000.0)
        if self.first is None or sample[1] < self.last[1]:  # type: ignore[index]
            self.first = sample  # the first, or the vehicle restarted
        self.last = sample

    def text(self) -> str:
        """``vehicle time 45.2 s (3.7x real time)``, or empty before any time."""
        if self.first is None or self.last is None:
            return ""
        wall = self.last[0] - self.first[0]
        rate = f" ({(self.last[1] - self.first[1]) / wall:.1f}x real time)" if wall > 1.0 else ""
        return f"vehicle time {self.last[1]:.1f} s{rate}"


class Progress:
    """One status line on stderr, rewritten at most every ``period_s`` (terminals only)."""

    def __init__(self, period_s: float = 1.0, stream: TextIO | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.live = self.stream.isatty()
        self.period_s = period_s
        self._next = 0.0
        self._shown = False

    def update(self, text: str, *, force: bool = False) -> None:
        """Show ``text`` (when due, or at once with ``force``)."""
        now = time.monotonic()
        if not self.live or (now < self._next and not force):
            return
        self._next = now + self.period_s
        self.stream.write(f"\r\x1b[K{text}")
        self.stream.flush()
        self._shown = True

    def done(self) -> None:
        """End the line (before the tool prints its summary)."""
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False
