"""The standard modes protocol's messages (issue 12, item 2), without sockets."""

from __future__ import annotations

import math

import pytest

from autopilot import modes, standard_modes
from autopilot.modes import FlightMode
from mavlink_dialect import mavlink as M


def test_every_mode_is_listed_once_with_its_heartbeat_custom_mode() -> None:
    listed = standard_modes.available_modes(0.0)
    assert isinstance(listed, list) and len(listed) == len(FlightMode)
    assert [m.mode_index for m in listed] == list(range(1, len(FlightMode) + 1))
    assert {m.number_modes for m in listed} == {len(FlightMode)}
    by_mode = {modes.decode(m.custom_mode): m for m in listed}
    assert set(by_mode) == set(FlightMode)
    altctl = by_mode[FlightMode.ALTCTL]
    assert altctl.standard_mode == M.MAV_STANDARD_MODE_ALTITUDE_HOLD and altctl.mode_name == ""
    for mode in (FlightMode.STABILIZED, FlightMode.OFFBOARD, FlightMode.HOLD):
        assert by_mode[mode].standard_mode == M.MAV_STANDARD_MODE_NON_STANDARD
        assert by_mode[mode].mode_name == standard_modes.NAMES[mode]
    # the wire carries them (CRC_EXTRA 134, as upstream)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    decoded = mav.decode(bytearray(listed[0].pack(mav)))
    assert decoded.get_type() == "AVAILABLE_MODES" and decoded.crc_extra == 134


@pytest.mark.parametrize("param2", [-1.0, 1.5, math.nan, float(len(FlightMode) + 1)])
def test_a_bad_mode_index_is_refused_with_a_reason(param2: float) -> None:
    why = standard_modes.available_modes(param2)
    assert isinstance(why, str) and "AVAILABLE_MODES" in why


def test_current_mode_names_the_intended_mode_after_a_failsafe() -> None:
    msg = standard_modes.current_mode(FlightMode.STABILIZED, FlightMode.OFFBOARD)
    assert msg.custom_mode == FlightMode.STABILIZED.custom_mode
    assert msg.intended_custom_mode == FlightMode.OFFBOARD.custom_mode
    assert standard_modes.current_mode(FlightMode.ALTCTL, None).standard_mode == \
        M.MAV_STANDARD_MODE_ALTITUDE_HOLD
    assert standard_modes.current_mode(FlightMode.HOLD, None).intended_custom_mode == 0


def test_set_standard_mode_enters_altitude_hold_and_fails_the_others() -> None:
    ok = standard_modes.from_standard_mode(float(M.MAV_STANDARD_MODE_ALTITUDE_HOLD))
    assert (ok.mode, ok.result) == (FlightMode.ALTCTL, M.MAV_RESULT_ACCEPTED)
    for bad in (M.MAV_STANDARD_MODE_POSITION_HOLD, M.MAV_STANDARD_MODE_MISSION, 200.0,
                math.nan):
        no = standard_modes.from_standard_mode(float(bad))
        assert no.mode is None and no.result == M.MAV_RESULT_FAILED
        assert no.reason is not None and "ALTITUDE_HOLD" in no.reason
