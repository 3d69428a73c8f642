"""COMMAND_LONG and COMMAND_INT: each command's rule, its MAV_RESULT and what follows it.

Every command for this vehicle is answered by one COMMAND_ACK (UNSUPPORTED for a command
it does not know), then by what was asked for (the message of REQUEST_MESSAGE, the
AUTOPILOT_VERSION of REQUEST_AUTOPILOT_CAPABILITIES...), as PX4 does.

- ARM_DISARM: arming needs an AHRS sample, no watchdog fault and a connected simulator
  (TEMPORARILY_REJECTED and a STATUSTEXT otherwise); disarming is allowed in the air (a
  kill switch: the vehicle has no land detector); param1 other than 0 or 1 is DENIED.
- REQUEST_MESSAGE: any message of :func:`autopilot.telemetry_source.build` that can be sent
  now; COMPONENT_INFORMATION, COMPONENT_METADATA and AVAILABLE_MODES are UNSUPPORTED
  (QGroundControl asks for them; never ACCEPTED without the message).
- SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL: the stream table of the link it came on.
- BA_DISTURBANCE: a body-frame torque and force for a duration, forwarded to the simulator;
  DENIED with a STATUSTEXT beyond the bounds of :class:`airframe.capability.Capability`
  (twice the vehicle's deliverable torque and maximum thrust, at most 600 s).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from airframe.capability import Capability
from autopilot import telemetry as tm
from autopilot.core import FlightCore
from autopilot.modes import FlightMode, from_do_set_mode
from autopilot.services.effects import Effect, Reply, Text, ToSim
from autopilot.services.mode_requests import request_mode
from autopilot.streams import StreamTable
from autopilot.telemetry_source import build
from mavlink_dialect import mavlink
from mavlink_dialect.constants import FORCE_ARM_DISARM_MAGIC
from mavlink_dialect.params_wire import as_integer

_M = mavlink
UNSENDABLE = frozenset({395, 397, 435})
"""COMPONENT_INFORMATION, COMPONENT_METADATA, AVAILABLE_MODES: requested by QGroundControl,
not sent by this vehicle, so UNSUPPORTED (never ACCEPTED)."""

Params = tuple[float, float, float, float, float, float, float]
Handler = Callable[["CommandService", Params, "StreamTable | None", list[Effect], list[Any]],
                   int]


def command_params(msg: Any) -> Params:
    """The seven parameters of a COMMAND_LONG, or of a COMMAND_INT (x, y as floats)."""
    if msg.get_type() == "COMMAND_INT":
        return (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                msg.z)
    return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
            msg.param7)


def disturbance_message(system_id: int, torque_nm: Any, force_n: Any,
                        duration_s: float) -> Any:
    """BA_DISTURBANCE for the simulator: a body-frame torque and force, starting now."""
    return _M.MAVLink_ba_disturbance_message(system_id, 0, 0, duration_s, list(torque_nm),
                                             list(force_n), 0)


class CommandService:
    """The vehicle's commands (no sockets: a decoded message in, effects out)."""

    def __init__(self, core: FlightCore) -> None:
        self.core = core

    def handle(self, msg: Any, streams: StreamTable | None) -> list[Effect]:
        """Effects of one COMMAND_LONG / COMMAND_INT; ``streams`` is its link's table."""
        if not self.core.for_us(msg):
            return []
        effects: list[Effect] = []
        handler = _HANDLERS.get(msg.command)
        after: list[Any] = []
        result = _M.MAV_RESULT_UNSUPPORTED if handler is None \
            else handler(self, command_params(msg), streams, effects, after)
        effects.append(Reply(_M.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())))
        effects.extend(Reply(m) for m in after)  # the ACK first, then what was asked for
        return effects

    def arm_disarm(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                   after: list[Any]) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM (param1 1 arm, 0 disarm; param2 21196 forces)."""
        st, core = self.core.state, self.core
        if p[0] == 1.0:
            if not st.has_sample or st.fault_watchdog or not st.sim_connected:
                effects.append(Text(_M.MAV_SEVERITY_CRITICAL, "arming denied: no AHRS data"))
                return _M.MAV_RESULT_TEMPORARILY_REJECTED
            if not st.armed:
                st.armed = True
                if core.mode is not FlightMode.OFFBOARD:
                    core.modes.capture_heading(st.sample.q)
                effects.append(Text(_M.MAV_SEVERITY_INFO, "armed"))
            return _M.MAV_RESULT_ACCEPTED
        if p[0] == 0.0:
            if st.armed:
                st.armed = False
                forced = p[1] == FORCE_ARM_DISARM_MAGIC
                effects.append(Text(_M.MAV_SEVERITY_INFO,
                                    "disarmed (forced)" if forced else "disarmed"))
            return _M.MAV_RESULT_ACCEPTED
        return _M.MAV_RESULT_DENIED

    def do_set_mode(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                    after: list[Any]) -> int:
        """MAV_CMD_DO_SET_MODE (base mode, PX4 main mode, sub mode)."""
        return request_mode(self.core, from_do_set_mode(p[0], p[1], p[2]), effects)

    def request_message(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                        after: list[Any]) -> int:
        """MAV_CMD_REQUEST_MESSAGE: the message now, after the ACK."""
        msg_id = p[0]
        if not math.isfinite(msg_id) or msg_id != int(msg_id) or int(msg_id) in UNSENDABLE:
            return _M.MAV_RESULT_UNSUPPORTED
        msg = build(self.core, int(msg_id))
        if msg is None:
            return _M.MAV_RESULT_UNSUPPORTED
        after.extend(msg if isinstance(msg, list) else [msg])  # a list: one per name
        return _M.MAV_RESULT_ACCEPTED

    def set_message_interval(self, p: Params, streams: StreamTable | None,
                             effects: list[Effect], after: list[Any]) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on the link it came on."""
        return _M.MAV_RESULT_DENIED if streams is None else streams.set_interval(p[0], p[1])

    def get_message_interval(self, p: Params, streams: StreamTable | None,
                             effects: list[Effect], after: list[Any]) -> int:
        """MAV_CMD_GET_MESSAGE_INTERVAL: MESSAGE_INTERVAL of the link it came on."""
        msg_id = as_integer(p[0])
        if streams is None or msg_id is None or not 0 <= msg_id <= 65535:
            return _M.MAV_RESULT_DENIED
        after.append(_M.MAVLink_message_interval_message(msg_id, streams.interval_us(msg_id)))
        return _M.MAV_RESULT_ACCEPTED

    def capabilities(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                     after: list[Any]) -> int:
        """MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: AUTOPILOT_VERSION."""
        after.append(tm.autopilot_version(self.core.system_id))
        return _M.MAV_RESULT_ACCEPTED

    def protocol_version(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                         after: list[Any]) -> int:
        """MAV_CMD_REQUEST_PROTOCOL_VERSION: PROTOCOL_VERSION."""
        after.append(tm.protocol_version())
        return _M.MAV_RESULT_ACCEPTED

    def home(self, p: Params, streams: StreamTable | None, effects: list[Effect],
             after: list[Any]) -> int:
        """MAV_CMD_GET_HOME_POSITION: HOME_POSITION once the simulator has sent its truth."""
        if self.core.state.home is None:
            return _M.MAV_RESULT_TEMPORARILY_REJECTED
        after.append(tm.home_position(*self.core.state.home))
        return _M.MAV_RESULT_ACCEPTED

    def disturbance(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                    after: list[Any]) -> int:
        """MAV_CMD_BA_DISTURBANCE: torque (N m) param1-3, force (N) 4-6, duration (s) 7."""
        values = [0.0 if math.isnan(v) else v for v in p]
        reason = Capability.of(self.core.vehicle).disturbance_reason(
            values[0:3], values[3:6], values[6])
        if reason is not None:
            effects.append(Text(_M.MAV_SEVERITY_WARNING, f"disturbance refused: {reason}",
                                to_sender=True))
            return _M.MAV_RESULT_DENIED
        if not self.core.state.sim_connected:
            return _M.MAV_RESULT_TEMPORARILY_REJECTED
        effects.append(ToSim(disturbance_message(self.core.system_id, values[0:3],
                                                 values[3:6], values[6])))
        return _M.MAV_RESULT_ACCEPTED


_HANDLERS: dict[int, Handler] = {
    _M.MAV_CMD_COMPONENT_ARM_DISARM: CommandService.arm_disarm,
    _M.MAV_CMD_DO_SET_MODE: CommandService.do_set_mode,
    _M.MAV_CMD_REQUEST_MESSAGE: CommandService.request_message,
    _M.MAV_CMD_SET_MESSAGE_INTERVAL: CommandService.set_message_interval,
    _M.MAV_CMD_GET_MESSAGE_INTERVAL: CommandService.get_message_interval,
    _M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: CommandService.capabilities,
    _M.MAV_CMD_REQUEST_PROTOCOL_VERSION: CommandService.protocol_version,
    _M.MAV_CMD_GET_HOME_POSITION: CommandService.home,
    _M.MAV_CMD_BA_DISTURBANCE: CommandService.disturbance,
}
