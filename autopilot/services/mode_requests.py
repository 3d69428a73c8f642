"""Mode changes: MAV_CMD_DO_SET_MODE (see :mod:`autopilot.services.commands`) and SET_MODE.

The rules are :mod:`autopilot.modes`; a change is broadcast as CURRENT_MODE (the standard
modes protocol), a refusal is reported by STATUSTEXT and by the result of the COMMAND_ACK
(SET_MODE has no ACK of its own: it is answered, as PX4 does, with a COMMAND_ACK for
MAV_CMD_DO_SET_MODE).
"""

from __future__ import annotations

from typing import Any

from autopilot.core import FlightCore
from autopilot.modes import ModeRequest, from_set_mode
from autopilot.services.effects import Broadcast, Effect, Reply, Text
from autopilot.standard_modes import current_mode
from mavlink_dialect import mavlink

_M = mavlink


def request_mode(core: FlightCore, request: ModeRequest, effects: list[Effect]) -> int:
    """Apply a parsed mode request; returns the MAV_RESULT, appends a refusal's text."""
    if request.mode is None:
        effects.append(Text(_M.MAV_SEVERITY_WARNING, f"mode change denied: {request.reason}"))
        return request.result
    st = core.state
    before = core.mode
    transition = core.modes.request(request.mode, core.now_us, st.last_setpoint_us,
                                    st.sample.q, height_valid=st.height.valid(core.now_us))
    if not transition.accepted:
        effects.append(Text(_M.MAV_SEVERITY_WARNING,
                            f"mode change denied: {transition.reason}"))
    if core.mode is not before:  # the standard modes protocol: CURRENT_MODE on a change
        effects.append(Broadcast(current_mode(core.mode, core.modes.intended)))
    return transition.result


def set_mode(core: FlightCore, msg: Any) -> list[Effect]:
    """SET_MODE (QGroundControl's way to change a PX4 mode): a COMMAND_ACK for DO_SET_MODE."""
    if msg.target_system not in (0, core.system_id):
        return []
    effects: list[Effect] = []
    result = request_mode(core, from_set_mode(msg.base_mode, msg.custom_mode), effects)
    effects.append(Reply(_M.MAVLink_command_ack_message(
        _M.MAV_CMD_DO_SET_MODE, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())))
    return effects
