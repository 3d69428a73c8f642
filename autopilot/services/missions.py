"""The mission protocol, for a vehicle without missions: it has none and clears at once.

QGroundControl and MAVSDK read the mission, fence and rally lists on connection
(MISSION_REQUEST_LIST for each ``mission_type``): each is answered with a MISSION_COUNT of
0; MISSION_CLEAR_ALL is acknowledged (MAV_MISSION_ACCEPTED).
"""

from __future__ import annotations

from typing import Any

from autopilot.core import FlightCore
from autopilot.services.effects import Effect, Reply
from mavlink_dialect import mavlink

_M = mavlink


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
    return [Reply(_M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                 _M.MAV_MISSION_ACCEPTED, msg.mission_type))]
