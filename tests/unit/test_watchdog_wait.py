"""When the autopilot's sample watchdog looks again (``autopilot.app.watchdog_wait_s``)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from autopilot.app import WATCHDOG_PERIODS, WATCHDOG_SLACK_S, watchdog_wait_s

PERIOD_S = 1.0 / 76.0
TIMEOUT_US = int(WATCHDOG_PERIODS * PERIOD_S * 1e6)
LONGEST_S = TIMEOUT_US * 1e-6 + WATCHDOG_SLACK_S


def test_one_period_before_the_first_sample_and_once_tripped() -> None:
    assert watchdog_wait_s(None, 5_000_000, TIMEOUT_US, PERIOD_S, False) == PERIOD_S
    assert watchdog_wait_s(4_990_000, 5_000_000, TIMEOUT_US, PERIOD_S, True) == PERIOD_S


def test_a_fresh_sample_sleeps_to_its_timeout_not_one_period() -> None:
    wait = watchdog_wait_s(5_000_000, 5_000_000, TIMEOUT_US, PERIOD_S, False)
    assert wait == LONGEST_S and wait > 2 * PERIOD_S


def test_a_clock_reset_to_a_new_simulation_never_sleeps_past_the_timeout() -> None:
    """The reviewer's case: 60 s of an old simulation, the clock back at 0 on a reconnect."""
    assert watchdog_wait_s(60_000_000, 0, TIMEOUT_US, PERIOD_S, False) == LONGEST_S


@given(last=st.integers(-10**12, 10**12), now=st.integers(-10**12, 10**12))
def test_always_between_one_period_and_the_timeout(last: int, now: int) -> None:
    wait = watchdog_wait_s(last, now, TIMEOUT_US, PERIOD_S, False)
    assert PERIOD_S <= wait <= LONGEST_S
    if now - last > TIMEOUT_US:  # timed out already: it looks again within one period
        assert wait == PERIOD_S
