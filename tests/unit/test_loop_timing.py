"""Loop statistics are never reset (issue 10, defect 11): a stall is one late period.

:class:`autopilot.perf.LoopTiming` fed with loop start times (us).  The autopilot with a
stopped simulator is in ``tests/integration/test_isolation.py``.
"""

from __future__ import annotations

import pytest

from autopilot.perf import LoopTiming

NOMINAL_US = 13_158
NOMINAL_S = NOMINAL_US * 1e-6


def run(timing: LoopTiming, start_us: int, loops: int) -> int:
    """``loops`` loop starts at the nominal period from ``start_us``; returns the last."""
    t = start_us
    for k in range(loops):
        t = start_us + k * NOMINAL_US
        timing.record(t)
    return t


def test_a_stall_is_one_late_period_and_is_kept() -> None:
    timing = LoopTiming(NOMINAL_S)
    last = run(timing, 0, 100)
    assert (timing.count, timing.late_count) == (99, 0)
    stall_us = 300_000  # the simulator stopped for 0.3 s
    run(timing, last + stall_us, 50)
    assert timing.count == 99 + 50  # the period across the stall is counted
    assert timing.late_count == 1
    assert timing.max_s == pytest.approx(stall_us * 1e-6)
    assert timing.min_s == pytest.approx(NOMINAL_S)
    assert timing.summary()["late_count"] == 1


def test_a_restarted_clock_skips_one_period_and_keeps_the_counts() -> None:
    timing = LoopTiming(NOMINAL_S)
    run(timing, 5_000_000, 100)
    timing.record(5_000_000 + 120 * NOMINAL_US)  # a late loop before the restart
    timing.watchdog_trips += 1
    before = (timing.count, timing.late_count, timing.max_s)
    timing.skip_period()  # a new simulator in lockstep: its time starts again from 0
    run(timing, 0, 10)
    assert timing.count == before[0] + 9  # the period across the restart is not counted
    assert (timing.late_count, timing.max_s) == before[1:]
    assert timing.min_s > 0 and timing.watchdog_trips == 1
    assert timing.summary()["watchdog_trips"] == 1


def test_a_clock_that_goes_back_gives_no_negative_period() -> None:
    timing = LoopTiming(NOMINAL_S)
    run(timing, 1_000_000, 10)
    assert timing.record(0) is None  # the clock went back: that period is skipped
    run(timing, NOMINAL_US, 10)
    assert timing.count == 9 + 10
    assert timing.min_s == pytest.approx(NOMINAL_S)
    assert timing.late_count == 0
