"""The mission protocol, for a vehicle without missions: none to read, none accepted.

The vehicle flies attitude and altitude modes only, so it stores no mission, fence or
rally point.  As PX4's mission manager answers, each message gets an answer (a client
never waits for a timeout):

- MISSION_REQUEST_LIST (QGroundControl and MAVSDK read the three lists on connection):
  MISSION_COUNT 0 of the same ``mission_type``.
- MISSION_CLEAR_ALL, and MISSION_COUNT 0 (an upload of nothing, PX4's other way to clear):
  MISSION_ACK ACCEPTED.
- MISSION_COUNT > 0 (an upload): MISSION_ACK ``MAV_MISSION_UNSUPPORTED`` of that
  ``mission_type`` and a STATUSTEXT saying why, where PX4 would request the first item.
- MISSION_ITEM / MISSION_ITEM_INT outside an upload: MISSION_ACK ``MAV_MISSION_ERROR``
  and a STATUSTEXT, as PX4 answers an item with no transfer in progress.
- MISSION_SET_CURRENT: a STATUSTEXT (PX4: "WP CURR CMD: Not in list" for an empty
  mission; the message has no ACK).  MAV_CMD_DO_SET_MISSION_CURRENT is DENIED with the
  same text (:data:`NO_MISSION`, :mod:`autopilot.services.commands`).
"""

from __future__ import annotations

from typing import Any

from autopilot.core import FlightCore
from autopilot.services.effects import Effect, Reply, Text
from mavlink_dialect import mavlink

_M = mavlink

WHY = "no missions: attitude and altitude modes only"
"""Why nothing is accepted: what the vehicle flies instead."""

KINDS = {_M.MAV_MISSION_TYPE_MISSION: "mission", _M.MAV_MISSION_TYPE_FENCE: "fence",
         _M.MAV_MISSION_TYPE_RALLY: "rally"}
"""The name of each ``mission_type`` in a text."""

NO_MISSION = f"set current mission item: {WHY}"
"""The text of MISSION_SET_CURRENT and MAV_CMD_DO_SET_MISSION_CURRENT."""


def _kind(mission_type: int) -> str:
    return KINDS.get(mission_type, f"mission type {mission_type}")


def _ack(msg: Any, result: int) -> Reply:
    """MISSION_ACK ``result`` of ``msg``'s mission type, to its sender."""
    return Reply(_M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                result, msg.mission_type))


def request_list(core: FlightCore, msg: Any) -> list[Effect]:
    """MISSION_REQUEST_LIST: MISSION_COUNT 0 of the same mission type."""
    if not core.for_us(msg):
        return []
    return [Reply(_M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                   0, msg.mission_type))]


def clear_all(core: FlightCore, msg: Any) -> list[Effect]:
    """MISSION_CLEAR_ALL: MISSION_ACK accepted."""
    if not core.for_us(msg):
        return []
    return [_ack(msg, _M.MAV_MISSION_ACCEPTED)]


def count(core: FlightCore, msg: Any) -> list[Effect]:
    """MISSION_COUNT: 0 clears (ACCEPTED); an upload is UNSUPPORTED, with the reason."""
    if not core.for_us(msg):
        return []
    if msg.count == 0:
        return [_ack(msg, _M.MAV_MISSION_ACCEPTED)]
    return [_ack(msg, _M.MAV_MISSION_UNSUPPORTED),
            Text(_M.MAV_SEVERITY_WARNING,
                 f"{_kind(msg.mission_type)} upload refused: {WHY}", to_sender=True)]


def item(core: FlightCore, msg: Any) -> list[Effect]:
    """MISSION_ITEM or MISSION_ITEM_INT, never asked for: MISSION_ACK ERROR (as PX4)."""
    if not core.for_us(msg):
        return []
    return [_ack(msg, _M.MAV_MISSION_ERROR),
            Text(_M.MAV_SEVERITY_WARNING,
                 f"{_kind(msg.mission_type)} item {msg.seq} ignored: no upload in progress "
                 f"({WHY})", to_sender=True)]


def set_current(core: FlightCore, msg: Any) -> list[Effect]:
    """MISSION_SET_CURRENT: the mission is empty, so no item can be current (a text)."""
    if not core.for_us(msg):
        return []
    return [Text(_M.MAV_SEVERITY_WARNING, f"{NO_MISSION} (item {msg.seq})", to_sender=True)]
