"""The standard modes protocol (https://mavlink.io/en/services/standard_modes.html), pure.

A ground station lists the vehicle's modes with MAV_CMD_REQUEST_MESSAGE AVAILABLE_MODES
(param2 0: every mode, i: the i-th from 1), follows CURRENT_MODE, and may enter a
standard mode with MAV_CMD_DO_SET_STANDARD_MODE.  As PX4 (``mode_util``), each flight
mode is one entry: ALTCTL is the standard ALTITUDE_HOLD, the others are this vehicle's
own, named as PX4 names them; ``custom_mode`` is the HEARTBEAT's.  The set of modes never
changes, so AVAILABLE_MODES_MONITOR's ``seq`` stays 0.

MAV_CMD_DO_SET_STANDARD_MODE with a standard mode the vehicle does not have is answered
MAV_RESULT_FAILED (the protocol's answer) with the reason.
"""

from __future__ import annotations

import math
from typing import Any

from autopilot.modes import FlightMode, ModeRequest
from mavlink_dialect import mavlink

_M = mavlink
NAMES: dict[FlightMode, str] = {
    FlightMode.STABILIZED: "Stabilized",
    FlightMode.ALTCTL: "Altitude",
    FlightMode.OFFBOARD: "Offboard",
    FlightMode.HOLD: "Hold",
}
"""Names as PX4 gives them in AVAILABLE_MODES (for the non-standard modes)."""
STANDARD: dict[FlightMode, int] = {FlightMode.ALTCTL: _M.MAV_STANDARD_MODE_ALTITUDE_HOLD}
"""The flight modes that are standard modes (the others are MAV_STANDARD_MODE_NON_STANDARD)."""
MODES: tuple[FlightMode, ...] = tuple(FlightMode)
"""Every mode, in AVAILABLE_MODES order (``mode_index`` = position + 1)."""
MONITOR_SEQ = 0


def standard_mode(mode: FlightMode) -> int:
    """MAV_STANDARD_MODE of ``mode`` (NON_STANDARD when it is none)."""
    return STANDARD.get(mode, _M.MAV_STANDARD_MODE_NON_STANDARD)


def available_mode(index: int) -> Any:
    """AVAILABLE_MODES of the mode at ``index`` (1-based); IndexError outside 1..len."""
    if not 1 <= index <= len(MODES):
        raise IndexError(f"mode index {index} is not in 1..{len(MODES)}")
    mode = MODES[index - 1]
    name = "" if mode in STANDARD else NAMES[mode]
    return _M.MAVLink_available_modes_message(len(MODES), index, standard_mode(mode),
                                              mode.custom_mode, 0, name.encode())


def available_modes(param2: float) -> list[Any] | str:
    """The AVAILABLE_MODES a REQUEST_MESSAGE asks for (param2: 0 all, i the i-th), or why not."""
    if not math.isfinite(param2) or not float(param2).is_integer() or param2 < 0:
        return f"AVAILABLE_MODES: mode index {param2!r} is not 0 (all) or an index"
    if param2 == 0:
        return [available_mode(i) for i in range(1, len(MODES) + 1)]
    try:
        return [available_mode(int(param2))]
    except IndexError as exc:
        return f"AVAILABLE_MODES: {exc}"


def current_mode(mode: FlightMode, intended: FlightMode | None) -> Any:
    """CURRENT_MODE: the mode now and the mode last commanded (0 if none was)."""
    return _M.MAVLink_current_mode_message(standard_mode(mode), mode.custom_mode,
                                           0 if intended is None else intended.custom_mode)


def monitor() -> Any:
    """AVAILABLE_MODES_MONITOR (the set never changes: seq 0)."""
    return _M.MAVLink_available_modes_monitor_message(MONITOR_SEQ)


def from_standard_mode(param1: float) -> ModeRequest:
    """Read MAV_CMD_DO_SET_STANDARD_MODE: the flight mode of standard mode ``param1``."""
    for mode, std in STANDARD.items():
        if param1 == std:
            return ModeRequest(mode, None, _M.MAV_RESULT_ACCEPTED)
    try:
        name = _M.enums["MAV_STANDARD_MODE"][int(param1)].name
    except (KeyError, ValueError, OverflowError):
        name = f"standard mode {param1!r}"
    have = ", ".join(_M.enums["MAV_STANDARD_MODE"][s].name for s in STANDARD.values())
    return ModeRequest(None, f"{name} is not a mode of this vehicle (it has {have})",
                       _M.MAV_RESULT_FAILED)
