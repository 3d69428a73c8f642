"""Injected time: the autopilot runs on the wall clock or on the simulator's samples.

In lockstep the clock is the timestamp of the last AHRS sample (simulated time), so the
same code is deterministic under test and flown in real time on :class:`WallClock`.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """A source of time in microseconds since the process started."""

    def now_us(self) -> int:
        """Current time (us)."""
        ...


class WallClock:
    """Monotonic wall clock, zero at construction."""

    def __init__(self) -> None:
        self._t0_ns = time.monotonic_ns()

    def now_us(self) -> int:
        """Microseconds since construction."""
        return (time.monotonic_ns() - self._t0_ns) // 1000


class SampleClock:
    """Simulated time, set from each sample's timestamp (lockstep); never goes back."""

    def __init__(self) -> None:
        self._t_us = 0

    def set_us(self, t_us: int) -> None:
        """Take the time of a new sample (ignored if older than the current time)."""
        if t_us > self._t_us:
            self._t_us = t_us

    def now_us(self) -> int:
        """Time of the latest sample (us)."""
        return self._t_us

    def reset(self) -> None:
        """Start again from 0 (a new simulation)."""
        self._t_us = 0
