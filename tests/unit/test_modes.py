"""PX4 flight modes: custom_mode encoding, DO_SET_MODE / SET_MODE parsing, the state machine."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot import quaternion as quat
from autopilot.modes import (
    DEFAULT_OFFBOARD_TIMEOUT_US,
    AutoSubMode,
    FlightMode,
    MainMode,
    ModeManager,
    base_mode_flags,
    decode,
    encode,
    from_do_set_mode,
    from_set_mode,
    parse_mode_name,
    split_custom_mode,
)
from mavlink_dialect import mavlink

CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
NAN = math.nan


def q_euler(roll: float, pitch: float, yaw: float) -> quat.Quat:
    return tuple(float(c) for c in quat.from_euler_zyx(roll, pitch, yaw))  # type: ignore[return-value]


def same_rotation(a: quat.Quat, b: quat.Quat, tol: float = 1e-9) -> bool:
    return abs(abs(float(np.dot(a, b))) - 1.0) < tol


# ----------------------------------------------------------------------------- numbers
def test_px4_numbers() -> None:
    assert [m.value for m in MainMode] == list(range(1, 12))
    assert (MainMode.MANUAL, MainMode.ALTCTL, MainMode.POSCTL, MainMode.AUTO, MainMode.ACRO,
            MainMode.OFFBOARD, MainMode.STABILIZED, MainMode.RATTITUDE) == tuple(range(1, 9))
    assert (AutoSubMode.READY, AutoSubMode.TAKEOFF, AutoSubMode.LOITER, AutoSubMode.MISSION,
            AutoSubMode.RTL, AutoSubMode.LAND) == tuple(range(1, 7))


def test_custom_mode_values() -> None:
    assert encode(FlightMode.STABILIZED) == 7 << 16 == 458752
    assert encode(FlightMode.OFFBOARD) == 6 << 16 == 393216
    assert encode(FlightMode.HOLD) == 4 << 16 | 3 << 24 == 50593792
    assert FlightMode.HOLD.custom_mode == 50593792
    assert split_custom_mode(50593792) == (4, 3)


def test_px4_names() -> None:
    assert FlightMode.STABILIZED.px4_name == "STABILIZED"
    assert FlightMode.OFFBOARD.px4_name == "OFFBOARD"
    assert FlightMode.HOLD.px4_name == "AUTO.LOITER"
    assert FlightMode.ALTCTL.px4_name == "ALTCTL"
    assert encode(FlightMode.ALTCTL) == 2 << 16


@pytest.mark.parametrize("mode", list(FlightMode))
def test_decode_inverts_encode(mode: FlightMode) -> None:
    assert decode(encode(mode)) is mode


def test_decode_others() -> None:
    assert decode(MainMode.POSCTL << 16) is None
    assert decode(MainMode.AUTO << 16 | AutoSubMode.MISSION << 24) is None
    assert decode(MainMode.AUTO << 16) is None
    assert decode(0) is None
    # as PX4, the sub mode of a non-AUTO main mode is ignored
    assert decode(MainMode.STABILIZED << 16 | 5 << 24) is FlightMode.STABILIZED
    # the low 16 bits are reserved
    assert decode(encode(FlightMode.OFFBOARD) | 0xFFFF) is FlightMode.OFFBOARD


@settings(max_examples=300, deadline=None)
@given(custom=st.integers(0, 2**32 - 1))
def test_decode_any_uint32(custom: int) -> None:
    mode = decode(custom)
    main, sub = split_custom_mode(custom)
    if mode is None:
        assert main not in (2, 6, 7) and (main, sub) != (4, 3)
    else:
        assert split_custom_mode(encode(mode))[0] == main
        if main == MainMode.AUTO:
            assert sub == AutoSubMode.LOITER


def test_base_mode_flags_as_px4() -> None:
    f = mavlink
    stab = base_mode_flags(FlightMode.STABILIZED, armed=False)
    assert stab == (f.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | f.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                    | f.MAV_MODE_FLAG_STABILIZE_ENABLED)
    assert base_mode_flags(FlightMode.ALTCTL, armed=False) == stab
    for mode in (FlightMode.OFFBOARD, FlightMode.HOLD):
        flags = base_mode_flags(mode, armed=True)
        assert flags == (f.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | f.MAV_MODE_FLAG_AUTO_ENABLED
                         | f.MAV_MODE_FLAG_GUIDED_ENABLED | f.MAV_MODE_FLAG_STABILIZE_ENABLED
                         | f.MAV_MODE_FLAG_SAFETY_ARMED)


# ----------------------------------------------------------------------------- names
@pytest.mark.parametrize(("text", "mode"), [
    ("stabilized", FlightMode.STABILIZED), ("STABILIZED", FlightMode.STABILIZED),
    ("Offboard", FlightMode.OFFBOARD), (" hold ", FlightMode.HOLD),
])
def test_parse_mode_name(text: str, mode: FlightMode) -> None:
    assert parse_mode_name(text) is mode
    assert parse_mode_name(mode.value) is mode


@pytest.mark.parametrize("text", ["posctl", "POSCTL", "auto.loiter", "", "manual"])
def test_parse_mode_name_lists_ours(text: str) -> None:
    with pytest.raises(ValueError) as err:
        parse_mode_name(text)
    for name in ("stabilized", "offboard", "hold"):
        assert name in str(err.value)


# ----------------------------------------------------------------------------- requests
@pytest.mark.parametrize(("p1", "p2", "p3", "mode"), [
    (CUSTOM, 7, 0, FlightMode.STABILIZED),
    (CUSTOM, 7, NAN, FlightMode.STABILIZED),
    (CUSTOM, 6, 0, FlightMode.OFFBOARD),
    (CUSTOM, 2, 0, FlightMode.ALTCTL),
    (CUSTOM, 6, NAN, FlightMode.OFFBOARD),
    (CUSTOM, 4, 3, FlightMode.HOLD),
    # MAVSDK may add SAFETY_ARMED to param1; other flags are ignored
    (CUSTOM | mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 4, 3, FlightMode.HOLD),
    (CUSTOM | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED, 7.0, 0.0, FlightMode.STABILIZED),
    # no custom mode flag: the base mode names the mode, as PX4's commander reads it
    (mavlink.MAV_MODE_STABILIZE_ARMED, 0, 0, FlightMode.STABILIZED),  # MAVProxy "mode 208"
    (mavlink.MAV_MODE_STABILIZE_DISARMED, NAN, NAN, FlightMode.STABILIZED),
])
def test_do_set_mode_accepted(p1: float, p2: float, p3: float, mode: FlightMode) -> None:
    req = from_do_set_mode(float(p1), float(p2), p3)
    assert req.mode is mode and req.reason is None and req.result == ACCEPTED


@pytest.mark.parametrize(("p1", "p2", "p3", "fragment"), [
    (CUSTOM, 3, 0, "POSCTL is not supported: no position control"),
    (CUSTOM, 1, 0, "MANUAL is not supported"),
    (CUSTOM, 5, 0, "ACRO is not supported"),
    (CUSTOM, 8, 0, "RATTITUDE is not supported"),
    (CUSTOM, 4, 4, "AUTO.MISSION is not supported"),
    (CUSTOM, 4, 5, "AUTO.RTL is not supported"),
    (CUSTOM, 4, 6, "AUTO.LAND is not supported"),
    (CUSTOM, 4, 2, "AUTO.TAKEOFF is not supported"),
    (CUSTOM, 4, 0, "AUTO is not supported"),
    (CUSTOM, 4, NAN, "AUTO is not supported"),
    (CUSTOM, 4, 99, "AUTO sub mode 99"),
    (CUSTOM, 42, 0, "unknown PX4 main mode 42"),
    (CUSTOM, 7.5, 0, "main mode"),
    (CUSTOM, NAN, 0, "main mode"),
    (CUSTOM, -1, 0, "main mode"),
    (CUSTOM, 7, 0.5, "sub mode"),
    (0, 7, 0, "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"),
    (mavlink.MAV_MODE_FLAG_AUTO_ENABLED, 4, 3, "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"),
    (CUSTOM, 0, 0, "no PX4 main mode in param2"),
    (7, 0, 0, "param1 7 holds the base mode flags"),  # MAVProxy "mode 7"
    (mavlink.MAV_MODE_MANUAL_ARMED, 0, 0, "CUSTOM_MODE_ENABLED: MANUAL is not"),
    (mavlink.MAV_MODE_GUIDED_DISARMED, 0, 0, "CUSTOM_MODE_ENABLED: POSCTL is not"),
    (mavlink.MAV_MODE_AUTO_ARMED, 0, 0, "CUSTOM_MODE_ENABLED: AUTO.MISSION is not"),
    (mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0, 0, "names no mode"),
    (NAN, 7, 0, "base mode"),
    (1.5, 7, 0, "base mode"),
])
def test_do_set_mode_denied(p1: float, p2: float, p3: float, fragment: str) -> None:
    req = from_do_set_mode(float(p1), float(p2), float(p3))
    assert req.mode is None
    assert req.result == DENIED
    assert req.reason is not None and fragment in req.reason


def test_do_set_mode_through_pymavlink_floats() -> None:
    msg = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                               CUSTOM, 4, 3, 0, 0, 0, 0)
    parsed = mavlink.MAVLink(None, 1, 1).parse_buffer(msg.pack(mavlink.MAVLink(None, 255, 0)))
    assert parsed is not None
    m = parsed[0]
    assert from_do_set_mode(m.param1, m.param2, m.param3).mode is FlightMode.HOLD


@pytest.mark.parametrize("mode", list(FlightMode))
def test_set_mode_accepted(mode: FlightMode) -> None:
    req = from_set_mode(CUSTOM, encode(mode))
    assert req.mode is mode and req.result == ACCEPTED


def test_set_mode_denied() -> None:
    req = from_set_mode(CUSTOM, MainMode.POSCTL << 16)
    assert req.mode is None and req.result == DENIED
    assert "POSCTL is not supported: no position control" in (req.reason or "")
    req = from_set_mode(0, encode(FlightMode.STABILIZED))
    assert req.mode is None and req.result == DENIED
    req = from_set_mode(mavlink.MAV_MODE_STABILIZE_ARMED, encode(FlightMode.OFFBOARD))
    assert req.mode is FlightMode.STABILIZED, "the base mode, not custom_mode, names it"
    req = from_set_mode(CUSTOM, MainMode.AUTO << 16 | AutoSubMode.MISSION << 24)
    assert req.mode is None and "AUTO.MISSION" in (req.reason or "")


def test_mode_results_never_claim_unsupported_command() -> None:
    for main in range(0, 13):
        for sub in (0, 1, 3, 4, 9, 200):
            for base in (0, CUSTOM):
                r = from_do_set_mode(float(base), float(main), float(sub)).result
                assert r in (ACCEPTED, DENIED)
                assert from_set_mode(base, main << 16 | sub << 24).result in (ACCEPTED, DENIED)


# ----------------------------------------------------------------------------- state machine
YAWED = q_euler(0.3, -0.2, 1.1)


def test_initial_state() -> None:
    mm = ModeManager()
    assert mm.mode is FlightMode.STABILIZED
    assert mm.hold_q == quat.IDENTITY
    assert mm.offboard_timeout_us == DEFAULT_OFFBOARD_TIMEOUT_US == 500_000
    assert mm.reference((0.0, 1.0, 0.0, 0.0), 0.9, 0.5) == (quat.IDENTITY, 0.5)


def test_initial_heading_from_initial_attitude() -> None:
    mm = ModeManager(initial_q=YAWED)
    assert same_rotation(mm.hold_q, q_euler(0.0, 0.0, 1.1))


def test_offboard_needs_a_setpoint_stream() -> None:
    mm = ModeManager()
    t = 10_000_000
    r = mm.request(FlightMode.OFFBOARD, t, None, YAWED)
    assert not r.accepted and r.result == TEMP_REJECTED and "SET_ATTITUDE_TARGET" in r.reason
    assert mm.mode is FlightMode.STABILIZED
    r = mm.request(FlightMode.OFFBOARD, t, t - 600_000, YAWED)  # stale
    assert not r.accepted and mm.mode is FlightMode.STABILIZED
    r = mm.request(FlightMode.OFFBOARD, t, t + 1_000, YAWED)    # from the future
    assert not r.accepted
    r = mm.request(FlightMode.OFFBOARD, t, t - 500_000, YAWED)  # exactly the timeout
    assert r.accepted and r.result == ACCEPTED and r.reason is None
    assert mm.mode is FlightMode.OFFBOARD


def test_offboard_reference_is_the_setpoint() -> None:
    mm = ModeManager()
    assert mm.request(FlightMode.OFFBOARD, 1_000, 900, YAWED).accepted
    target = q_euler(0.1, 0.2, 0.3)
    assert mm.reference(target, 0.7, 0.5) == (target, 0.7)


def test_offboard_loss_falls_back_to_stabilized() -> None:
    mm = ModeManager()
    t0 = 5_000_000
    assert mm.request(FlightMode.OFFBOARD, t0, t0, quat.IDENTITY).accepted
    assert mm.tick(t0 + 400_000, t0, YAWED) is None
    assert mm.tick(t0 + 500_000, t0, YAWED) is None
    assert mm.mode is FlightMode.OFFBOARD
    text = mm.tick(t0 + 500_001, t0, YAWED)
    assert text is not None and "STABILIZED" in text and len(text) <= 50
    assert mm.mode is FlightMode.STABILIZED
    assert same_rotation(mm.hold_q, q_euler(0.0, 0.0, 1.1))
    assert mm.tick(t0 + 600_000, t0, YAWED) is None  # reported once


def test_offboard_stays_while_setpoints_flow() -> None:
    mm = ModeManager()
    assert mm.request(FlightMode.OFFBOARD, 0, 0, quat.IDENTITY).accepted
    for k in range(1, 200):
        now = k * 13_158
        assert mm.tick(now, now - 20_000, quat.IDENTITY) is None
    assert mm.mode is FlightMode.OFFBOARD


def test_timeout_follows_com_of_loss_t() -> None:
    mm = ModeManager()
    mm.set_offboard_timeout_s(1.0)
    assert mm.offboard_timeout_us == 1_000_000
    assert mm.request(FlightMode.OFFBOARD, 2_000_000, 1_200_000, quat.IDENTITY).accepted
    assert mm.tick(2_100_000, 1_200_000, quat.IDENTITY) is None
    assert mm.tick(2_300_000, 1_200_000, quat.IDENTITY) is not None
    short = ModeManager(offboard_timeout_us=100_000)
    assert not short.request(FlightMode.OFFBOARD, 1_000_000, 850_000, quat.IDENTITY).accepted


def test_tick_outside_offboard_does_nothing() -> None:
    for mode in (FlightMode.STABILIZED, FlightMode.HOLD):
        mm = ModeManager()
        assert mm.request(mode, 0, None, YAWED).accepted
        hold = mm.hold_q
        assert mm.tick(10_000_000, None, quat.IDENTITY) is None
        assert mm.mode is mode and mm.hold_q == hold


def test_hold_and_stabilized_capture_heading_at_entry() -> None:
    mm = ModeManager()
    assert mm.request(FlightMode.HOLD, 0, None, YAWED).accepted
    assert mm.mode is FlightMode.HOLD
    assert same_rotation(mm.hold_q, q_euler(0.0, 0.0, 1.1))
    assert mm.reference(q_euler(1.0, 0.0, 0.0), 0.7, 0.5) == (mm.hold_q, 0.5)
    other = q_euler(0.0, 0.1, -2.0)
    assert mm.request(FlightMode.STABILIZED, 0, None, other).accepted
    assert same_rotation(mm.hold_q, q_euler(0.0, 0.0, -2.0))
    # requesting the current mode is accepted and changes nothing
    before = mm.hold_q
    assert mm.request(FlightMode.STABILIZED, 0, None, YAWED).accepted
    assert mm.hold_q == before


def test_leaving_offboard_by_request_captures_heading() -> None:
    mm = ModeManager()
    assert mm.request(FlightMode.OFFBOARD, 0, 0, quat.IDENTITY).accepted
    assert mm.request(FlightMode.HOLD, 1, 0, YAWED).accepted
    assert same_rotation(mm.hold_q, q_euler(0.0, 0.0, 1.1))


@pytest.mark.parametrize("bad", [(0.0, 0.0, 0.0, 0.0), (NAN, 0.0, 0.0, 1.0),
                                 (math.inf, 0.0, 0.0, 0.0)])
def test_invalid_attitude_keeps_previous_hold(bad: quat.Quat) -> None:
    mm = ModeManager(initial_q=YAWED)
    before = mm.hold_q
    assert mm.request(FlightMode.HOLD, 0, None, bad).accepted
    assert mm.hold_q == before
    mm.capture_heading(bad)
    assert mm.hold_q == before


angles = st.floats(-math.pi, math.pi, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(roll=angles, pitch=st.floats(-1.4, 1.4), yaw=angles, scale=st.floats(0.1, 10.0))
def test_level_with_heading_keeps_yaw_only(roll: float, pitch: float, yaw: float,
                                           scale: float) -> None:
    q = q_euler(roll, pitch, yaw)
    mm = ModeManager()
    mm.capture_heading(tuple(scale * c for c in q))  # not unit: normalised first
    h = mm.hold_q
    assert math.isclose(quat.norm(h), 1.0, abs_tol=1e-12)
    assert h[1] == 0.0 and h[2] == 0.0
    r, p, y = quat.to_euler_zyx(h)
    assert abs(r) < 1e-12 and abs(p) < 1e-12
    assert abs(math.remainder(y - yaw, 2 * math.pi)) < 1e-9
    assert same_rotation(h, quat.level_with_heading(q))


def test_altctl_needs_a_height_estimate_and_falls_back_without_one() -> None:
    mm = ModeManager()
    r = mm.request(FlightMode.ALTCTL, 1_000, None, YAWED)
    assert not r.accepted and r.result == TEMP_REJECTED and "height estimate" in r.reason
    assert mm.mode is FlightMode.STABILIZED
    r = mm.request(FlightMode.ALTCTL, 1_000, None, YAWED, height_valid=True)
    assert r.accepted and mm.mode is FlightMode.ALTCTL
    assert same_rotation(mm.hold_q, q_euler(0.0, 0.0, 1.1))
    assert mm.yaw_sp_rad == pytest.approx(1.1)
    assert mm.tick(2_000, None, YAWED, height_valid=True) is None
    text = mm.tick(3_000, None, YAWED, height_valid=False)
    assert text is not None and "STABILIZED" in text and mm.mode is FlightMode.STABILIZED
