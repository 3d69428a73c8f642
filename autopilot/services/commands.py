"""COMMAND_LONG and COMMAND_INT: each command's rule, its MAV_RESULT and what follows it.

Every command for this vehicle is answered by one COMMAND_ACK (UNSUPPORTED for a command
it does not know), then by what was asked for (the message of REQUEST_MESSAGE, the
AUTOPILOT_VERSION of REQUEST_AUTOPILOT_CAPABILITIES...), as PX4 does.

- ARM_DISARM: arming needs an AHRS sample, no watchdog fault and a connected simulator
  (TEMPORARILY_REJECTED and a STATUSTEXT otherwise), and in STABILIZED or ALTCTL with
  fresh sticks the throttle low (PX4's rule,
  :func:`autopilot.prearm.arming_denied`; TEMPORARILY_REJECTED and PX4's
  text; a forced arm, param2 21196, skips it as PX4's); disarming is allowed in the air,
  landed or not (a kill switch); param1 must be exactly 1 or 0 (PX4 rounds it, so 0.3
  disarms there: not with an in-air disarm), another value is DENIED with PX4's text;
  param2 is rounded as PX4's Commander does.
- REQUEST_MESSAGE: any message of :func:`autopilot.telemetry_source.build` that can be sent
  now; AVAILABLE_MODES (param2 0: every mode, i: the i-th; another index DENIED with a
  text, :mod:`autopilot.standard_modes`); COMPONENT_METADATA and COMPONENT_INFORMATION
  (the component metadata over MAVLink FTP, :mod:`autopilot.component_metadata`).
- DO_SET_STANDARD_MODE: the standard modes protocol (ALTITUDE_HOLD is ALTCTL; another
  standard mode FAILED with a text, as the protocol says).
- SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL: the stream table of the link it came on
  (an interval below -1 is DENIED with a text: MAVLink defines -1, 0 and > 0 only).
- DO_SET_MISSION_CURRENT, MISSION_START: DENIED with a text, as PX4 answers them with an
  empty mission (:mod:`~autopilot.services.missions`).
- A command of :data:`UNSUPPORTED_TEXTS` (takeoff, land, reboot...): UNSUPPORTED and one
  STATUSTEXT with the reason and what to do instead.
- BA_SIM_RESET (the reset over MAVLink): :meth:`CommandService.sim_reset`; its ACK comes
  later, from :mod:`autopilot.sim_session`.
- BA_SIM_SETUP (seed, noise, test stand, gyro range for the simulator's next reset):
  :meth:`CommandService.sim_setup`; its ACK is the simulator's, later.
- BA_GCS_LOCKSTEP (a ground station joins or leaves the lockstep gate):
  :func:`autopilot.services.lockstep_gate.command`.
- INJECT_FAILURE (PX4's failure injection, behind SYS_FAILURE_EN):
  :mod:`autopilot.services.failure_injection`; its ACK is the simulator's, later.
- BA_DISTURBANCE: a body-frame torque and force for a duration, forwarded to the simulator;
  DENIED with a STATUSTEXT beyond the bounds of :class:`airframe.capability.Capability`
  (twice the vehicle's deliverable torque and maximum thrust, at most 600 s).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from airframe.capability import Capability
from autopilot import standard_modes
from autopilot import telemetry as tm
from autopilot.component_metadata import (
    component_information_message,
    component_metadata_message,
    metadata_files,
)
from autopilot.core import RESET_TIMEOUT_US, FlightCore, PendingReset
from autopilot.manual import sticks_fresh
from autopilot.modes import FlightMode, from_do_set_mode
from autopilot.prearm import ahrs_refusal, arming_denied
from autopilot.services import failure_injection, lockstep_gate, missions
from autopilot.services.effects import Broadcast, Effect, Reply, Text, ToSim
from autopilot.services.mode_requests import request_mode
from autopilot.streams import StreamTable
from autopilot.telemetry_source import build
from mavlink_dialect import mavlink
from mavlink_dialect.constants import (
    FORCE_ARM_DISARM_MAGIC,
    sim_reset_reason,
    sim_setup_reason,
)
from mavlink_dialect.params_wire import as_integer

_M = mavlink

METADATA = {_M.MAVLINK_MSG_ID_COMPONENT_METADATA: component_metadata_message,
            _M.MAVLINK_MSG_ID_COMPONENT_INFORMATION: component_information_message}
FIRMWARE = ".".join(map(str, tm.VERSION))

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
        self._sender = (0, 0)  # the system and component of the command being handled

    def handle(self, msg: Any, streams: StreamTable | None) -> list[Effect]:
        """Effects of one COMMAND_LONG / COMMAND_INT; ``streams`` is its link's table."""
        if not self.core.for_us(msg):
            return []
        effects: list[Effect] = []
        handler = _HANDLERS.get(msg.command)
        after: list[Any] = []
        self._sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if handler is None:
            result = _M.MAV_RESULT_UNSUPPORTED
            if msg.command in UNSUPPORTED_TEXTS:
                effects.append(Text(_M.MAV_SEVERITY_WARNING, UNSUPPORTED_TEXTS[msg.command],
                                    to_sender=True))
        else:
            result = handler(self, command_params(msg), streams, effects, after)
        if result == ACK_LATER:
            return effects
        effects.append(Reply(_M.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())))
        effects.extend(Reply(m) for m in after)  # the ACK first, then what was asked for
        return effects

    def arm_disarm(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                   after: list[Any]) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM (param1 1 arm, 0 disarm; param2 21196 forces)."""
        st, core = self.core.state, self.core
        # param1 exactly 1 or 0 (float32 on the wire: exact).  PX4 rounds it (0.3 disarms);
        # here a disarm stops the motors even in the air (a kill switch), so a stray value
        # must not: it gets PX4's refusal text instead (review R4).
        action = {1.0: 1, 0.0: 0}.get(p[0], -1)
        forced = lround(p[1]) == FORCE_ARM_DISARM_MAGIC
        if action == 1:
            no_ahrs = ahrs_refusal(core)  # forced or not: the law needs samples
            if no_ahrs is not None:
                effects.append(Text(_M.MAV_SEVERITY_CRITICAL, no_ahrs))
                return _M.MAV_RESULT_TEMPORARILY_REJECTED
            denied = None if st.armed or forced else arming_denied(core)
            if denied is not None:  # PX4: the throttle stick of a manual mode
                effects.append(Text(_M.MAV_SEVERITY_CRITICAL, denied))
                return _M.MAV_RESULT_TEMPORARILY_REJECTED
            if not st.armed:
                st.armed = True
                st.rc_lost_us = None
                if not sticks_fresh(st.sticks_us, core.now_us, core.step_config.rc_loss_us / 1e6):
                    st.sticks = st.sticks_us = None  # stale: not a stick flight to lose
                if core.mode is not FlightMode.OFFBOARD:
                    core.modes.capture_heading(st.sample.q)
                effects.append(Text(_M.MAV_SEVERITY_INFO, "armed"))
            return _M.MAV_RESULT_ACCEPTED
        if action == 0:
            if st.armed:
                st.armed = False
                effects.append(Text(_M.MAV_SEVERITY_INFO,
                                    "disarmed (forced)" if forced else "disarmed"))
            return _M.MAV_RESULT_ACCEPTED
        effects.append(Text(_M.MAV_SEVERITY_CRITICAL,
                            f"Unsupported ARM_DISARM param: {p[0]:.3f}"))  # PX4's text
        return _M.MAV_RESULT_DENIED

    def do_set_mode(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                    after: list[Any]) -> int:
        """MAV_CMD_DO_SET_MODE (base mode, PX4 main mode, sub mode)."""
        return request_mode(self.core, from_do_set_mode(p[0], p[1], p[2]), effects)

    def request_message(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                        after: list[Any]) -> int:
        """MAV_CMD_REQUEST_MESSAGE: the message now, after the ACK."""
        msg_id = p[0]
        if not math.isfinite(msg_id) or msg_id != int(msg_id):
            return _M.MAV_RESULT_UNSUPPORTED
        if msg_id == _M.MAVLINK_MSG_ID_AVAILABLE_MODES:
            modes = standard_modes.available_modes(p[1])
            if isinstance(modes, str):
                effects.append(Text(_M.MAV_SEVERITY_WARNING, modes))
                return _M.MAV_RESULT_DENIED
            after.extend(modes)
            return _M.MAV_RESULT_ACCEPTED
        if msg_id in METADATA:
            files = metadata_files(self.core.params.definitions, firmware_version=FIRMWARE)
            after.append(METADATA[int(msg_id)](files, self.core.time_boot_ms))
            return _M.MAV_RESULT_ACCEPTED
        msg = build(self.core, int(msg_id))
        if msg is None:
            return _M.MAV_RESULT_UNSUPPORTED
        after.extend(msg if isinstance(msg, list) else [msg])  # a list: one per name
        return _M.MAV_RESULT_ACCEPTED

    def set_standard_mode(self, p: Params, streams: StreamTable | None,
                          effects: list[Effect], after: list[Any]) -> int:
        """MAV_CMD_DO_SET_STANDARD_MODE (param1 the MAV_STANDARD_MODE)."""
        return request_mode(self.core, standard_modes.from_standard_mode(p[0]), effects)

    def set_message_interval(self, p: Params, streams: StreamTable | None,
                             effects: list[Effect], after: list[Any]) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on the link it came on (param2 < -1 is DENIED)."""
        if p[1] < -1:  # MAVLink defines -1 (off), 0 (default) and > 0 (us) only
            effects.append(Text(_M.MAV_SEVERITY_WARNING,
                                f"message interval {p[1]:g} us refused: -1 stops, 0 is the "
                                "default, > 0 is the interval in us", to_sender=True))
            return _M.MAV_RESULT_DENIED
        return _M.MAV_RESULT_DENIED if streams is None else streams.set_interval(p[0], p[1])

    def set_mission_current(self, p: Params, streams: StreamTable | None,
                            effects: list[Effect], after: list[Any]) -> int:
        """MAV_CMD_DO_SET_MISSION_CURRENT: DENIED, the mission is empty (as PX4's)."""
        effects.append(Text(_M.MAV_SEVERITY_WARNING, missions.NO_MISSION, to_sender=True))
        return _M.MAV_RESULT_DENIED

    def mission_start(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                      after: list[Any]) -> int:
        """MAV_CMD_MISSION_START: DENIED, no valid mission (as PX4's Commander)."""
        effects.append(Text(_M.MAV_SEVERITY_WARNING, f"mission start denied: {missions.WHY}",
                            to_sender=True))
        return _M.MAV_RESULT_DENIED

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


    def sim_reset(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                  after: list[Any]) -> int:
        """MAV_CMD_BA_SIM_RESET: roll, pitch, yaw (deg), rates (deg/s), height (m); NaN keeps.

        Refused at once without a simulator link or with a second reset pending
        (TEMPORARILY_REJECTED), or with an infinite param, an angle or a height the
        simulator would refuse (DENIED, :func:`mavlink_dialect.constants.sim_reset_reason`:
        the vehicle stays armed); else the flight is
        reset (:meth:`~autopilot.core.FlightCore.reset_flight`) and the command forwarded
        to the simulator; the ACK comes later (:mod:`autopilot.sim_session`): one COMMAND_ACK
        to the sender, ACCEPTED with the first sample of the new state, the simulator's
        failure, or FAILED after :data:`~autopilot.core.RESET_TIMEOUT_US`.
        """
        core = self.core
        why = None
        if not core.state.sim_connected:
            why, result = "no simulator link", _M.MAV_RESULT_TEMPORARILY_REJECTED
        elif core.pending_reset is not None:
            why, result = "a reset is in progress", _M.MAV_RESULT_TEMPORARILY_REJECTED
        elif (bad := sim_reset_reason(p)) is not None:  # before disarming: the sim would too
            why, result = f"{bad} (NaN keeps a value)", _M.MAV_RESULT_DENIED
        if why is not None:
            effects.append(Text(_M.MAV_SEVERITY_WARNING, f"reset refused: {why}",
                                to_sender=True))
            return result
        before = core.mode
        core.reset_flight()
        if core.mode is not before:  # the standard modes protocol: CURRENT_MODE on a change
            effects.append(Broadcast(standard_modes.current_mode(core.mode, None)))
        core.pending_reset = PendingReset(_M.MAV_CMD_BA_SIM_RESET, self._sender,
                                          core.now_us + RESET_TIMEOUT_US)
        shown = ", ".join("keep" if math.isnan(v) else f"{v:g}" for v in p)
        effects.append(Text(_M.MAV_SEVERITY_INFO,
                            f"reset: disarmed, STABILIZED; simulator to ({shown})"))
        effects.append(ToSim.command(core.sim_system_id, _M.MAV_CMD_BA_SIM_RESET, p))
        return ACK_LATER


    def sim_setup(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                  after: list[Any]) -> int:
        """MAV_CMD_BA_SIM_SETUP: seed (two 24-bit halves), noise, test stand, gyro ranges.

        For the simulator's next reset (nothing changes in flight).  Refused at once without
        a simulator link or with a setup awaiting its answer (TEMPORARILY_REJECTED), or with
        a value :func:`mavlink_dialect.constants.sim_setup_reason` refuses (DENIED, a
        STATUSTEXT naming the param and the rule); else forwarded to the simulator, whose
        COMMAND_ACK is the one final ACK to the sender (:mod:`autopilot.sim_session`;
        FAILED after :data:`~autopilot.core.RESET_TIMEOUT_US` or when the link is lost).
        """
        core = self.core
        why = None
        if not core.state.sim_connected:
            why, result = "no simulator link", _M.MAV_RESULT_TEMPORARILY_REJECTED
        elif core.pending_setup is not None:
            why, result = "a setup is in progress", _M.MAV_RESULT_TEMPORARILY_REJECTED
        elif (bad := sim_setup_reason(p)) is not None:
            why, result = f"{bad} (NaN keeps a value)", _M.MAV_RESULT_DENIED
        if why is not None:
            effects.append(Text(_M.MAV_SEVERITY_WARNING, f"setup refused: {why}",
                                to_sender=True))
            return result
        core.pending_setup = PendingReset(_M.MAV_CMD_BA_SIM_SETUP, self._sender,
                                          core.now_us + RESET_TIMEOUT_US)
        effects.append(ToSim.command(core.sim_system_id, _M.MAV_CMD_BA_SIM_SETUP, p))
        return ACK_LATER

    def inject_failure(self, p: Params, streams: StreamTable | None, effects: list[Effect],
                       after: list[Any]) -> int:
        """MAV_CMD_INJECT_FAILURE: :func:`autopilot.services.failure_injection.inject`."""
        result = failure_injection.inject(self.core, p, self._sender, effects)
        return ACK_LATER if result is None else result


ACK_LATER = -1
"""A handler's result meaning "no COMMAND_ACK now": it is sent when the outcome is known."""

_HANDLERS: dict[int, Handler] = {
    _M.MAV_CMD_COMPONENT_ARM_DISARM: CommandService.arm_disarm,
    _M.MAV_CMD_DO_SET_MODE: CommandService.do_set_mode,
    _M.MAV_CMD_DO_SET_STANDARD_MODE: CommandService.set_standard_mode,
    _M.MAV_CMD_REQUEST_MESSAGE: CommandService.request_message,
    _M.MAV_CMD_SET_MESSAGE_INTERVAL: CommandService.set_message_interval,
    _M.MAV_CMD_GET_MESSAGE_INTERVAL: CommandService.get_message_interval,
    _M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: CommandService.capabilities,
    _M.MAV_CMD_REQUEST_PROTOCOL_VERSION: CommandService.protocol_version,
    _M.MAV_CMD_GET_HOME_POSITION: CommandService.home,
    _M.MAV_CMD_BA_DISTURBANCE: CommandService.disturbance,
    _M.MAV_CMD_BA_SIM_RESET: CommandService.sim_reset,
    _M.MAV_CMD_BA_SIM_SETUP: CommandService.sim_setup,
    _M.MAV_CMD_INJECT_FAILURE: CommandService.inject_failure,
    _M.MAV_CMD_BA_GCS_LOCKSTEP: lockstep_gate.command,
    _M.MAV_CMD_DO_SET_MISSION_CURRENT: CommandService.set_mission_current,
    _M.MAV_CMD_MISSION_START: CommandService.mission_start,
}

UNSUPPORTED_TEXTS: dict[int, str] = {
    _M.MAV_CMD_NAV_TAKEOFF: "takeoff not supported: arm in ALTCTL and raise the throttle",
    _M.MAV_CMD_NAV_LAND: "land not supported: in ALTCTL hold the throttle low to descend, "
                         "then disarm",
    _M.MAV_CMD_NAV_RETURN_TO_LAUNCH: "return not supported (no position control): fly back "
                                     "in ALTCTL or STABILIZED",
    _M.MAV_CMD_DO_REPOSITION: "reposition not supported (no position control): fly in "
                              "ALTCTL or STABILIZED",
    _M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: "reboot/shutdown not supported: restart the "
                                          "autopilot process",
    _M.MAV_CMD_DO_FLIGHTTERMINATION: "flight termination not supported: a forced disarm "
                                     "(ARM_DISARM 0, 21196) stops the motors",
    _M.MAV_CMD_DO_MOTOR_TEST: "motor test not supported: arm in STABILIZED and raise the "
                              "throttle",
    _M.MAV_CMD_DO_SET_ACTUATOR: "set actuator not supported: the motors follow the "
                                "attitude law only",
}
"""The reason and what to do instead, sent once with the UNSUPPORTED ACK of each command a
PX4 user tries first.  Other unknown commands get the ACK alone: ground stations send some
on every connection, and a text each would flood the user."""


def lround(value: float) -> int | None:
    """``value`` to the nearest integer, halves away from zero; None for NaN and infinities.

    C's ``lroundf``, as PX4's Commander reads ARM_DISARM's param1 and param2.
    """
    if not math.isfinite(value):
        return None
    return int(math.copysign(math.floor(abs(value) + 0.5), value))
