"""The current value of each telemetry message the vehicle can send (no I/O).

:func:`build` gives the message for a MAVLink id from the vehicle's core, or None when it
cannot be sent now (the attitude messages before the first AHRS sample, HOME_POSITION
before the first ground truth, ids this vehicle does not send).  Used for the streams, for
MAV_CMD_REQUEST_MESSAGE and for the flight log.  For the ids of :data:`MULTI` it gives a
list: NAMED_VALUE_FLOAT and DEBUG_VECT carry the law's internals under several names
(:data:`~autopilot.telemetry.NAMED_VALUES`, :data:`~autopilot.telemetry.DEBUG_VECTS`), one
message per name, all sent whenever the stream is due.  ESC_STATUS and ESC_INFO report the
simulator's rotor speeds (:data:`ROTORS`), none before they arrive.

``build(core, msg_id, fast=True)`` gives the hot messages of the streams
(:data:`FAST`) as :class:`~mavlink_dialect.fastcodec.Payload`: the same fields packed once,
without the pymavlink object, framed per link in the same bytes.
"""

from __future__ import annotations

import math
import time
from typing import Any

from autopilot import quaternion as quat
from autopilot import standard_modes
from autopilot import telemetry as tm
from autopilot.altitude import HOME_ALT_M
from autopilot.core import FlightCore
from autopilot.law import lyapunov_w_scalar
from autopilot.manual import stick_pulses, sticks_fresh
from autopilot.prearm import prearm_refusal
from autopilot.state import RotorSpeeds
from mavlink_dialect import fastcodec, mavlink

_M = mavlink
NEEDS_SAMPLE = frozenset({_M.MAVLINK_MSG_ID_ATTITUDE, _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                          _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
                          _M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, _M.MAVLINK_MSG_ID_DEBUG_VECT})
"""Messages that report the AHRS sample: not sent (nor ACCEPTED on request) before one."""
HEIGHT = frozenset({_M.MAVLINK_MSG_ID_ALTITUDE, _M.MAVLINK_MSG_ID_VFR_HUD})
"""Messages of the height estimate (:mod:`autopilot.altitude`): none without one (no baro
data: a simulator without HIL_SENSOR, or none for a second), and UNSUPPORTED on request.
LOCAL_POSITION_NED is not sent: with no horizontal estimate its x, y would be invented."""
ROTORS = frozenset({_M.MAVLINK_MSG_ID_ESC_STATUS, _M.MAVLINK_MSG_ID_ESC_INFO})
"""Messages of the simulator's rotor speeds (:class:`~autopilot.state.RotorSpeeds`): none
before the first whole report nor once the last is older than :data:`ROTOR_TIMEOUT_US`
(no simulator: no ESC telemetry, as PX4 sends none without ``esc_status``), and UNSUPPORTED
on request.  Their ``time_usec``: the autopilot time the report arrived at (PX4 stamps
``esc_status`` with its own clock when its simulator interface publishes it)."""
ROTOR_TIMEOUT_US = 1_000_000
"""Rotor speeds older than this (autopilot time; the simulator reports them every 8
periods, ~105 ms) are not reported; nor are those of a clock that started again."""
MULTI = frozenset({_M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, _M.MAVLINK_MSG_ID_DEBUG_VECT})
"""Ids for which :func:`build` gives a list of messages (one per name)."""
FAST: dict[int, Any] = {
    getattr(_M, f"MAVLINK_MSG_ID_{name}"): fastcodec.payload_packer(name)
    for name in ("HEARTBEAT", "ATTITUDE_QUATERNION", "ATTITUDE", "ATTITUDE_TARGET",
                 "BA_CONTROLLER_STATUS", "SYS_STATUS", "EXTENDED_SYS_STATE", "ALTITUDE",
                 "VFR_HUD", "ACTUATOR_OUTPUT_STATUS", "RC_CHANNELS")}
"""Message id -> the payload packer :func:`build` uses with ``fast``."""
_FAST_ALL: dict[int, Any] = {
    **FAST, **{getattr(_M, f"MAVLINK_MSG_ID_{name}"): fastcodec.text_payload_packer(name)
               for name in ("NAMED_VALUE_FLOAT", "DEBUG_VECT")},
    **{getattr(_M, f"MAVLINK_MSG_ID_{name}"): fastcodec.payload_packer(name)
       for name in ("ESC_STATUS", "ESC_INFO")}}
"""With the packers of :data:`MULTI`'s messages (text names): each of the list a payload;
and of the ESC messages (payloads once the fast codec has them, pymavlink's classes until)."""


def build(core: FlightCore, msg_id: int, fast: bool = False) -> Any:
    """The current value of telemetry message ``msg_id``, or None if it cannot be sent now.

    A list of messages for the ids of :data:`MULTI`; with ``fast``, a
    :class:`~mavlink_dialect.fastcodec.Payload` for those of :data:`FAST`.
    """
    builder = _BUILDERS.get(msg_id)
    if builder is None or (msg_id in NEEDS_SAMPLE and not core.state.has_sample):
        return None
    return builder(core, _FAST_ALL.get(msg_id) if fast else None)


def _heartbeat(core: FlightCore, mk: Any) -> Any:
    st = core.state
    return tm.heartbeat(core.mode, armed=st.armed, critical=st.fault_watchdog, make=mk)


def _attitude_quaternion(core: FlightCore, mk: Any) -> Any:
    s = core.state.sample
    return tm.attitude_quaternion(core.time_boot_ms, s.q, s.omega_rad_s, mk)


def _attitude(core: FlightCore, mk: Any) -> Any:
    s = core.state.sample
    return tm.attitude(core.time_boot_ms, s.q, s.omega_rad_s, mk)


def _attitude_target(core: FlightCore, mk: Any) -> Any:
    st = core.state
    return tm.attitude_target(core.time_boot_ms, st.q_ref, st.thrust, mk)


def _controller_status(core: FlightCore, mk: Any) -> Any:
    return controller_status(core, mk) if core.state.last_output else None


def _named_values(core: FlightCore, mk: Any) -> Any:
    return tm.named_values(controller_status(core), mk) if core.state.last_output else None


def _debug_vects(core: FlightCore, mk: Any) -> Any:
    return tm.debug_vects(controller_status(core), mk) if core.state.last_output else None


def _height_valid(core: FlightCore) -> bool:
    """The baro height estimate is current: valid, and from a simulator still connected.

    In lockstep the clock is the samples' time, which stops with the simulator: without
    the connection, the last estimate would stay "valid" for ever (review R3).
    """
    st = core.state
    return st.sim_connected and st.height.valid(core.now_us)


def _sys_status(core: FlightCore, mk: Any) -> Any:
    st = core.state
    return tm.sys_status(load=st.load,
                         ahrs_healthy=st.sim_connected and st.has_sample and not st.fault_watchdog,
                         logging=st.logging, prearm_ok=st.armed or prearm_refusal(core) is None,
                         baro=None if st.baro_time_us is None else _height_valid(core),
                         make=mk)


def _extended_sys_state(core: FlightCore, mk: Any) -> Any:
    return tm.extended_sys_state(core.state.land.state, mk)


def _altitude(core: FlightCore, mk: Any) -> Any:
    height = core.state.height
    if not _height_valid(core):
        return None
    return tm.altitude(core.now_us, height.height_m, HOME_ALT_M, mk)


def _vfr_hud(core: FlightCore, mk: Any) -> Any:
    st = core.state
    if not _height_valid(core):
        return None
    # the throttle of the motors: 0 while disarmed (as PX4), whatever the setpoint holds
    return tm.vfr_hud(st.sample.q, st.thrust if st.armed else 0.0,
                      HOME_ALT_M + st.height.height_m,
                      st.height.climb_m_s, mk)


def _fresh_rotors(core: FlightCore) -> RotorSpeeds | None:
    """The latest rotor speeds if within :data:`ROTOR_TIMEOUT_US`, else None."""
    rotors = core.state.rotors
    received = rotors.received_us
    if not core.state.sim_connected or received is None \
            or not 0 <= core.now_us - received <= ROTOR_TIMEOUT_US:
        return None  # gone with the simulator: in lockstep its clock stops with it (R2)
    return rotors


def _esc_status(core: FlightCore, mk: Any) -> Any:
    rotors = _fresh_rotors(core)
    return None if rotors is None else tm.esc_status(rotors.received_us, rotors.speeds_rad_s,
                                                     make=mk)


def _esc_info(core: FlightCore, mk: Any) -> Any:
    rotors = _fresh_rotors(core)
    return None if rotors is None else tm.esc_info(rotors.received_us, rotors.counter, make=mk)


def _home_position(core: FlightCore, mk: Any) -> Any:
    home = core.state.home
    return tm.home_position(*home) if home is not None else None


def _actuator_output_status(core: FlightCore, mk: Any) -> Any:
    return tm.actuator_output_status(core.now_us, core.state.commands, mk)


def _servo_output_raw(core: FlightCore, mk: Any) -> Any:
    return tm.servo_output_raw(core.now_us, core.state.commands)


def _system_time(core: FlightCore, mk: Any) -> Any:
    return _M.MAVLink_system_time_message(int(time.time() * 1e6), core.time_boot_ms % 2**32)


_BUILDERS: dict[int, Any] = {
    _M.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
    _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
    _M.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    _M.MAVLINK_MSG_ID_ATTITUDE_TARGET: _attitude_target,
    _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS: _controller_status,
    _M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: _named_values,
    _M.MAVLINK_MSG_ID_DEBUG_VECT: _debug_vects,
    _M.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
    _M.MAVLINK_MSG_ID_ALTITUDE: _altitude,
    _M.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
    _M.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
    _M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: _actuator_output_status,
    _M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: _servo_output_raw,
    _M.MAVLINK_MSG_ID_ESC_STATUS: _esc_status,
    _M.MAVLINK_MSG_ID_ESC_INFO: _esc_info,
    _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: lambda core, mk: core.state.truth,
    _M.MAVLINK_MSG_ID_RC_CHANNELS: lambda core, mk: rc_channels(core, mk),
    _M.MAVLINK_MSG_ID_SYSTEM_TIME: _system_time,
    _M.MAVLINK_MSG_ID_CURRENT_MODE:
        lambda core, mk: standard_modes.current_mode(core.mode, core.modes.intended),
    _M.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR: lambda core, mk: standard_modes.monitor(),
    _M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: lambda core, mk: tm.autopilot_version(core.system_id),
    _M.MAVLINK_MSG_ID_PROTOCOL_VERSION: lambda core, mk: tm.protocol_version(),
}
"""Message id -> ``builder(core, make)``: what :func:`build` dispatches to."""


def controller_status(core: FlightCore, make: Any = None) -> Any:
    """BA_CONTROLLER_STATUS of the last step: torques, saturation, faults, W, loop timing.

    ``make``: what builds it from its fields (None: the pymavlink class).
    """
    st = core.state
    out = st.last_output
    assert out is not None
    gains = core.law.gains
    demand = out.law.demand_nm
    saturated = 0
    for i in range(3):
        if abs(demand[i]) > gains.gamma_max_nm[i]:
            saturated |= 1 << i
    fault = (1 if out.law.fault else 0) | (2 if st.fault_watchdog else 0)
    q_e = quat.error(st.sample.q, st.q_ref)
    w = lyapunov_w_scalar(q_e, st.sample.omega_rad_s, core.vehicle.inertia_kg_m2,
                          gains.kappa, sign_selection=core.law.sign_selection)
    t = core.timing
    return (make or _M.MAVLink_ba_controller_status_message)(
        core.now_us, [0.0 if math.isnan(d) else d for d in demand], list(out.law.gamma_nm),
        saturated, fault, gains.kappa, w if math.isfinite(w) else 0.0, _finite(t.mean_s),
        _finite(t.min_s) if t.count else 0.0, t.max_s, _finite(t.rms_error_s), t.late_count,
        t.count, t.watchdog_trips)


def rc_channels(core: FlightCore, make: Any = None) -> Any:
    """RC_CHANNELS: the sticks in use on their RC_MAP_* channels, while fresh, else None.

    (:func:`autopilot.manual.stick_pulses`; ``chancount`` the highest mapped channel,
    ``rssi`` 255, unknown.)  Whichever input set them, MANUAL_CONTROL or an RC override.
    """
    st, p = core.state, core.params
    if st.sticks is None or not sticks_fresh(st.sticks_us, core.now_us,
                                             float(p.value("COM_RC_LOSS_T"))):
        return None
    rc_map = [int(p.value(f"RC_MAP_{n}")) for n in ("ROLL", "PITCH", "THROTTLE", "YAW")]
    return (make or _M.MAVLink_rc_channels_message)(core.time_boot_ms, max(rc_map),
                                                    *stick_pulses(st.sticks, rc_map), 255)


def _finite(value: float) -> float:
    return value if math.isfinite(value) else 0.0
