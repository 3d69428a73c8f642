"""Per-link telemetry rates: PX4 defaults, SET_MESSAGE_INTERVAL semantics, the scheduler."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.streams import (
    DISABLED,
    EVERY_LOOP,
    NOT_AVAILABLE,
    OFF,
    LinkKind,
    StreamTable,
    default_rates_hz,
)
from mavlink_dialect import mavlink as m

LOOP_US = round(1e6 / 76)  # 13158 us, the 76 Hz control loop
ACCEPTED = m.MAV_RESULT_ACCEPTED
DENIED = m.MAV_RESULT_DENIED

HEARTBEAT = m.MAVLINK_MSG_ID_HEARTBEAT
ATTITUDE = m.MAVLINK_MSG_ID_ATTITUDE
ATT_Q = m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
BA = m.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS
HIL_Q = m.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
HOME = m.MAVLINK_MSG_ID_HOME_POSITION
SYS_STATUS = m.MAVLINK_MSG_ID_SYS_STATUS

REQUIRED = (HEARTBEAT, SYS_STATUS, m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, ATTITUDE, ATT_Q,
            m.MAVLINK_MSG_ID_ATTITUDE_TARGET, HOME, m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
            m.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, BA, HIL_Q, m.MAVLINK_MSG_ID_TIMESYNC,
            m.MAVLINK_MSG_ID_SYSTEM_TIME)


def table(kind: str = "normal") -> StreamTable:
    return StreamTable(kind, loop_period_us=LOOP_US)


def count_sends(t: StreamTable, msg_id: int, times: list[int]) -> list[int]:
    return [now for now in times if t.due(msg_id, now)]


# ----------------------------------------------------------------------------- defaults
@pytest.mark.parametrize("kind", ["normal", "onboard"])
def test_every_required_message_is_known(kind: str) -> None:
    t = table(kind)
    for msg_id in REQUIRED:
        assert t.supports(msg_id)
        assert t.interval_us(msg_id) != NOT_AVAILABLE


# PX4 mavlink_main.cpp configure_streams_to_default (and HEARTBEAT 1 Hz from task_main)
PX4_NORMAL_HZ = {HEARTBEAT: 1.0, SYS_STATUS: 1.0, m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
                 ATTITUDE: 15.0, ATT_Q: 10.0, m.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
                 HOME: 0.5, m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0}
PX4_ONBOARD_HZ = {HEARTBEAT: 1.0, SYS_STATUS: 5.0, m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
                  ATTITUDE: 100.0, ATT_Q: 50.0, m.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
                  HOME: 0.5, m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
                  m.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0}
# Not PX4's: no TIMESYNC requests of our own on the onboard link (we only answer them).


@pytest.mark.parametrize(("kind", "px4"), [("normal", PX4_NORMAL_HZ),
                                           ("onboard", PX4_ONBOARD_HZ)])
def test_defaults_follow_px4(kind: str, px4: dict[int, float]) -> None:
    rates = default_rates_hz(kind)
    t = table(kind)
    for msg_id, hz in px4.items():
        assert rates[msg_id] == hz
        assert t.interval_us(msg_id) == max(round(1e6 / hz), LOOP_US)


def test_our_defaults() -> None:
    n, o = table("normal"), table("onboard")
    assert n.interval_us(BA) == 100_000
    assert o.interval_us(BA) == 50_000
    assert n.interval_us(HIL_Q) == DISABLED  # ground truth only on request
    assert o.interval_us(HIL_Q) == DISABLED
    assert n.interval_us(m.MAVLINK_MSG_ID_TIMESYNC) == DISABLED
    assert o.interval_us(m.MAVLINK_MSG_ID_TIMESYNC) == DISABLED
    assert n.interval_us(m.MAVLINK_MSG_ID_SYSTEM_TIME) == DISABLED


@pytest.mark.parametrize("kind", ["normal", "onboard"])
def test_mavsdk_attitude_streams_on_both_links(kind: str) -> None:
    enabled = dict(table(kind).streamed())
    assert ATTITUDE in enabled and ATT_Q in enabled
    assert enabled[HEARTBEAT] == 1_000_000


def test_streamed_lists_enabled_in_table_order() -> None:
    t = table("normal")
    ids = [msg_id for msg_id, _ in t.streamed()]
    assert ids[0] == HEARTBEAT
    assert HIL_Q not in ids
    assert ids == [i for i in default_rates_hz("normal") if i in ids]
    assert all(interval >= LOOP_US for _, interval in t.streamed())


def test_invalid_construction() -> None:
    with pytest.raises(ValueError):
        StreamTable("telemetry", loop_period_us=LOOP_US)
    with pytest.raises(ValueError):
        StreamTable("normal", loop_period_us=0)
    assert StreamTable(LinkKind.ONBOARD, loop_period_us=LOOP_US).kind is LinkKind.ONBOARD


def test_rate_overrides() -> None:
    t = StreamTable("normal", loop_period_us=LOOP_US,
                    rates_hz={HIL_Q: 5.0, ATTITUDE: OFF, m.MAVLINK_MSG_ID_VFR_HUD: EVERY_LOOP})
    assert t.interval_us(HIL_Q) == 200_000
    assert t.interval_us(ATTITUDE) == DISABLED
    assert t.interval_us(m.MAVLINK_MSG_ID_VFR_HUD) == LOOP_US


# ----------------------------------------------------------------------------- SET_MESSAGE_INTERVAL
def test_set_interval_disable_default_and_value() -> None:
    t = table("normal")
    assert t.set_interval(ATT_Q, -1) == ACCEPTED
    assert t.interval_us(ATT_Q) == DISABLED
    assert not any(t.due(ATT_Q, k * LOOP_US) for k in range(200))
    assert ATT_Q not in dict(t.streamed())
    assert t.set_interval(ATT_Q, 0) == ACCEPTED
    assert t.interval_us(ATT_Q) == 100_000
    assert t.set_interval(ATT_Q, 50_000.0) == ACCEPTED
    assert t.interval_us(ATT_Q) == 50_000
    assert t.set_interval(float(ATT_Q), 250_000) == ACCEPTED  # param1 arrives as a float
    assert t.interval_us(ATT_Q) == 250_000


def test_set_interval_faster_than_loop_reports_loop() -> None:
    t = table("normal")
    assert t.set_interval(ATTITUDE, 1_000) == ACCEPTED  # 1 kHz asked
    assert t.interval_us(ATTITUDE) == LOOP_US
    times = [k * LOOP_US for k in range(100)]
    assert len(count_sends(t, ATTITUDE, times)) == 100


def test_set_interval_enables_a_default_off_stream() -> None:
    t = table("normal")
    assert t.set_interval(HIL_Q, 100_000) == ACCEPTED
    assert t.interval_us(HIL_Q) == 100_000
    assert t.set_interval(HIL_Q, 0) == ACCEPTED  # back to the default: off
    assert t.interval_us(HIL_Q) == DISABLED


def test_any_negative_interval_disables() -> None:
    t = table("onboard")
    assert t.set_interval(ATTITUDE, -5) == ACCEPTED
    assert t.interval_us(ATTITUDE) == DISABLED


@pytest.mark.parametrize(("msg_id", "interval"), [
    (m.MAVLINK_MSG_ID_GPS_RAW_INT, 100_000),   # a message we do not produce
    (999_999, 100_000),                        # no such message
    (HEARTBEAT, 500_000),                      # fixed rate, as PX4
    (HEARTBEAT, -1),
    (math.nan, 100_000),
    (30.5, 100_000),
    (-1, 100_000),
    (2**24, 100_000),
    (ATT_Q, math.nan),
    (ATT_Q, 2.0**31),
])
def test_set_interval_denied(msg_id: float, interval: float) -> None:
    t = table("normal")
    before = t.streamed()
    assert t.set_interval(msg_id, interval) == DENIED
    assert t.streamed() == before


def test_interval_of_unknown_message_is_not_available() -> None:
    assert table().interval_us(m.MAVLINK_MSG_ID_GPS_RAW_INT) == NOT_AVAILABLE
    assert table().default_interval_us(m.MAVLINK_MSG_ID_GPS_RAW_INT) == NOT_AVAILABLE


def test_set_rate_hz() -> None:
    t = table("normal")
    assert t.set_rate_hz(BA, 20.0) == ACCEPTED and t.interval_us(BA) == 50_000
    assert t.set_rate_hz(BA, EVERY_LOOP) == ACCEPTED and t.interval_us(BA) == LOOP_US
    assert t.set_rate_hz(BA, OFF) == ACCEPTED and t.interval_us(BA) == DISABLED
    assert t.set_rate_hz(BA, math.nan) == DENIED


# ----------------------------------------------------------------------------- scheduler
def test_first_call_sends() -> None:
    t = table("normal")
    assert t.due(HEARTBEAT, 123_456)
    assert not t.due(HEARTBEAT, 123_456 + LOOP_US)
    assert not t.due(m.MAVLINK_MSG_ID_GPS_RAW_INT, 0)
    assert not t.due(HIL_Q, 0)  # disabled on normal


@pytest.mark.parametrize(("msg_id", "hz"), [(HEARTBEAT, 1.0), (ATTITUDE, 15.0),
                                            (ATT_Q, 10.0), (HOME, 0.5), (BA, 10.0)])
def test_average_rate_is_exact_on_a_steady_loop(msg_id: int, hz: float) -> None:
    t = table("normal")
    seconds = 60
    times = [k * LOOP_US for k in range(76 * seconds)]
    sent = len(count_sends(t, msg_id, times))
    assert abs(sent - hz * seconds) <= 1


@settings(max_examples=40, deadline=None)
@given(hz=st.sampled_from([0.5, 1.0, 2.0, 5.0, 10.0, 15.0, 25.0, 30.0]),
       jitter=st.lists(st.integers(-LOOP_US // 4, LOOP_US // 4), min_size=800, max_size=800),
       start=st.integers(0, 10**12))
def test_rate_robust_to_loop_jitter(hz: float, jitter: list[int], start: int) -> None:
    t = StreamTable("normal", loop_period_us=LOOP_US, rates_hz={BA: hz})
    times = [start + k * LOOP_US + j for k, j in enumerate(jitter)]
    sends = count_sends(t, BA, times)
    duration_s = (times[-1] - times[0]) * 1e-6
    interval = round(1e6 / hz)
    assert abs(len(sends) - duration_s * hz) <= 2
    gaps = [b - a for a, b in zip(sends, sends[1:], strict=False)]
    assert all(g >= interval - 2 * LOOP_US for g in gaps)


@settings(max_examples=40, deadline=None)
@given(interval=st.sampled_from([2 * LOOP_US + 123, 5 * LOOP_US, 100_000, 333_333]),
       jitter=st.lists(st.integers(-LOOP_US // 8, LOOP_US // 8), min_size=400, max_size=400))
def test_sends_stay_phase_locked_within_half_a_loop(interval: int, jitter: list[int]) -> None:
    """Each send is at the loop nearest its slot ``s0 + k interval`` (half-loop tolerance)."""
    t = table("normal")
    assert t.set_interval(BA, interval) == ACCEPTED
    times = [7_000_000 + k * LOOP_US + j for k, j in enumerate(jitter)]
    sends = count_sends(t, BA, times)
    assert len(sends) >= 2
    for k, s in enumerate(sends):
        deviation = s - (sends[0] + k * interval)
        assert -LOOP_US / 2 <= deviation < 0.75 * LOOP_US


@settings(max_examples=30, deadline=None)
@given(jitter=st.lists(st.integers(-LOOP_US // 3, LOOP_US // 3), min_size=100, max_size=100))
def test_every_loop_stream_sends_every_loop(jitter: list[int]) -> None:
    t = table("onboard")
    t.set_interval(BA, 1000)  # as gcs fly asks: shorter than a loop
    t.set_interval(HIL_Q, 1000)
    times = [10**9 + k * LOOP_US + j for k, j in enumerate(jitter)]
    assert len(count_sends(t, BA, times)) == len(times)
    assert len(count_sends(t, HIL_Q, times)) == len(times)
    assert len(count_sends(t, ATTITUDE, times)) == len(times)  # 100 Hz > loop rate


def test_time_going_backwards_resets() -> None:
    t = table("normal")
    assert t.due(HEARTBEAT, 50_000_000)
    assert not t.due(HEARTBEAT, 50_500_000)
    assert t.due(HEARTBEAT, 1_000)             # clock restarted (new simulation)
    assert not t.due(HEARTBEAT, 1_000 + 500_000)
    assert t.due(HEARTBEAT, 1_000 + 1_000_000)


def test_no_burst_after_a_stall() -> None:
    t = table("normal")
    times = [k * LOOP_US for k in range(76)]
    count_sends(t, ATT_Q, times)
    resume = times[-1] + 3_000_000                  # the loop stalled for 3 s
    after = [resume + k * LOOP_US for k in range(76)]
    sends = count_sends(t, ATT_Q, after)
    assert sends[0] == resume
    gaps = [b - a for a, b in zip(sends, sends[1:], strict=False)]
    assert all(g >= 100_000 - 2 * LOOP_US for g in gaps)
    assert abs(len(sends) - 10) <= 1


def test_new_interval_takes_effect_at_once() -> None:
    t = table("normal")
    assert t.due(HOME, 0)
    assert not t.due(HOME, LOOP_US)
    assert t.set_interval(HOME, 100_000) == ACCEPTED
    assert t.due(HOME, 2 * LOOP_US)
    assert not t.due(HOME, 3 * LOOP_US)


def test_due_all_and_restart() -> None:
    t = table("normal")
    first = t.due_all(0)
    assert first == [i for i, _ in t.streamed()]
    assert t.due_all(LOOP_US) == []
    t.restart()
    assert t.due_all(2 * LOOP_US) == first


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 40_000), min_size=1, max_size=400),
       st.sampled_from(["normal", "onboard"]))
def test_due_all_fast_path_equals_due_on_every_stream(steps: list[int], kind: str) -> None:
    fast = StreamTable(kind, loop_period_us=13_158)
    slow = StreamTable(kind, loop_period_us=13_158)
    fast.set_interval(m.MAVLINK_MSG_ID_ATTITUDE_TARGET, 40_000)
    slow.set_interval(m.MAVLINK_MSG_ID_ATTITUDE_TARGET, 40_000)
    now = 0
    for dt in steps:
        now += dt
        expected = [mid for mid, _ in slow.streamed() if slow.due(mid, now)]
        assert fast.due_all(now) == expected


_IDS = [m.MAVLINK_MSG_ID_ATTITUDE_TARGET, m.MAVLINK_MSG_ID_SYS_STATUS,
        m.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, m.MAVLINK_MSG_ID_ALTITUDE,
        m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW]
_OPS = st.one_of(
    st.tuples(st.just("step"), st.integers(0, 60_000) | st.sampled_from([LOOP_US, 2 * LOOP_US])),
    st.tuples(st.just("back"), st.integers(1, 300_000)),
    st.tuples(st.just("interval"), st.tuples(st.sampled_from(_IDS),
                                             st.sampled_from([-1, 0, 5_000, 13_158, 19_737,
                                                              40_000, 99_999, 1_000_000]))),
    st.tuples(st.just("restart"), st.none()))


@settings(max_examples=80, deadline=None)
@given(st.lists(_OPS, min_size=1, max_size=300), st.sampled_from(["normal", "onboard"]))
def test_due_all_equals_due_through_changes_and_time_going_back(ops: list[tuple[str, Any]],
                                                                kind: str) -> None:
    """The heap of :meth:`StreamTable.due_all` against :meth:`StreamTable.due` on each
    stream: through stalls, time going backwards, changes of interval and restarts."""
    fast = StreamTable(kind, loop_period_us=LOOP_US)
    slow = StreamTable(kind, loop_period_us=LOOP_US)
    now = 500_000
    for op, arg in ops:
        if op == "interval":
            assert fast.set_interval(*arg) == slow.set_interval(*arg)
            continue
        if op == "restart":
            fast.restart()
            slow.restart()
            continue
        now = now + arg if op == "step" else max(0, now - arg)
        expected = [mid for mid, _ in slow.streamed() if slow.due(mid, now)]
        assert fast.due_all(now) == expected


def test_due_all_sends_a_stream_at_exactly_half_a_loop_before_its_time() -> None:
    """``now == next - loop/2`` is due (the heap's edge), as :meth:`StreamTable.due` says."""
    fast, slow = table("normal"), table("normal")
    msg = m.MAVLINK_MSG_ID_ATTITUDE_TARGET
    interval = LOOP_US + LOOP_US // 2  # next - loop/2 falls on the next step exactly
    for t in (fast, slow):
        t.set_interval(msg, interval)
    sent = 0
    for k in range(40):
        now = 1_000_000 + k * LOOP_US
        expected = [mid for mid, _ in slow.streamed() if slow.due(mid, now)]
        got = fast.due_all(now)
        assert got == expected
        sent += msg in got
    assert abs(sent - 40 / 1.5) <= 1  # phase-locked: the average rate is the requested one
