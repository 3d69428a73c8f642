"""The current value of each telemetry message the vehicle can send (no I/O).

:func:`build` gives the message for a MAVLink id from the vehicle's core, or None when it
cannot be sent now (the attitude messages before the first AHRS sample, HOME_POSITION
before the first ground truth, ids this vehicle does not send).  Used for the streams, for
MAV_CMD_REQUEST_MESSAGE and for the flight log.  For the ids of :data:`MULTI` it gives a
list: NAMED_VALUE_FLOAT and DEBUG_VECT carry the law's internals under several names
(:data:`~autopilot.telemetry.NAMED_VALUES`, :data:`~autopilot.telemetry.DEBUG_VECTS`), one
message per name, all sent whenever the stream is due.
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
from mavlink_dialect import mavlink

_M = mavlink
NEEDS_SAMPLE = frozenset({_M.MAVLINK_MSG_ID_ATTITUDE, _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                          _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
                          _M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, _M.MAVLINK_MSG_ID_DEBUG_VECT})
"""Messages that report the AHRS sample: not sent (nor ACCEPTED on request) before one."""
HEIGHT = frozenset({_M.MAVLINK_MSG_ID_ALTITUDE, _M.MAVLINK_MSG_ID_VFR_HUD})
"""Messages of the height estimate (:mod:`autopilot.altitude`): none without one (no baro
data: a simulator without HIL_SENSOR, or none for a second), and UNSUPPORTED on request.
LOCAL_POSITION_NED is not sent: with no horizontal estimate its x, y would be invented."""
MULTI = frozenset({_M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, _M.MAVLINK_MSG_ID_DEBUG_VECT})
"""Ids for which :func:`build` gives a list of messages (one per name)."""


def build(core: FlightCore, msg_id: int) -> Any:
    """The current value of telemetry message ``msg_id``, or None if it cannot be sent now.

    A list of messages for the ids of :data:`MULTI`.
    """
    now_ms = core.time_boot_ms
    st = core.state
    s = st.sample
    if not st.has_sample and msg_id in NEEDS_SAMPLE:
        return None
    if msg_id == _M.MAVLINK_MSG_ID_HEARTBEAT:
        return tm.heartbeat(core.mode, armed=st.armed, critical=st.fault_watchdog)
    if msg_id == _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        return tm.attitude_quaternion(now_ms, s.q, s.omega_rad_s)
    if msg_id == _M.MAVLINK_MSG_ID_ATTITUDE:
        return tm.attitude(now_ms, s.q, s.omega_rad_s)
    if msg_id == _M.MAVLINK_MSG_ID_ATTITUDE_TARGET:
        return tm.attitude_target(now_ms, st.q_ref, st.thrust)
    if msg_id == _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS:
        return controller_status(core) if st.last_output else None
    if msg_id == _M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
        return tm.named_values(controller_status(core)) if st.last_output else None
    if msg_id == _M.MAVLINK_MSG_ID_DEBUG_VECT:
        return tm.debug_vects(controller_status(core)) if st.last_output else None
    if msg_id == _M.MAVLINK_MSG_ID_SYS_STATUS:
        return tm.sys_status(load=st.load, ahrs_healthy=not st.fault_watchdog and st.has_sample,
                             logging=st.logging)
    if msg_id == _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        return tm.extended_sys_state(st.land.state)
    if msg_id in HEIGHT:
        if not st.height.valid(core.now_us):
            return None
        h = st.height.height_m
        if msg_id == _M.MAVLINK_MSG_ID_ALTITUDE:
            return tm.altitude(core.now_us, h, HOME_ALT_M)
        return tm.vfr_hud(s.q, st.thrust, HOME_ALT_M + h, st.height.climb_m_s)
    if msg_id == _M.MAVLINK_MSG_ID_HOME_POSITION:
        return tm.home_position(*st.home) if st.home is not None else None
    if msg_id == _M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS:
        return tm.actuator_output_status(core.now_us, st.commands)
    if msg_id == _M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
        return tm.servo_output_raw(core.now_us, st.commands)
    if msg_id == _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
        return st.truth
    if msg_id == _M.MAVLINK_MSG_ID_RC_CHANNELS:
        return rc_channels(core)
    if msg_id == _M.MAVLINK_MSG_ID_SYSTEM_TIME:
        return _M.MAVLink_system_time_message(int(time.time() * 1e6), now_ms % 2**32)
    if msg_id == _M.MAVLINK_MSG_ID_CURRENT_MODE:
        return standard_modes.current_mode(core.mode, core.modes.intended)
    if msg_id == _M.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR:
        return standard_modes.monitor()
    if msg_id == _M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return tm.autopilot_version(core.system_id)
    if msg_id == _M.MAVLINK_MSG_ID_PROTOCOL_VERSION:
        return tm.protocol_version()
    return None


def controller_status(core: FlightCore) -> Any:
    """BA_CONTROLLER_STATUS of the last step: torques, saturation, faults, W, loop timing."""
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
    return _M.MAVLink_ba_controller_status_message(
        core.now_us, [0.0 if math.isnan(d) else d for d in demand], list(out.law.gamma_nm),
        saturated, fault, gains.kappa, w if math.isfinite(w) else 0.0, _finite(t.mean_s),
        _finite(t.min_s) if t.count else 0.0, t.max_s, _finite(t.rms_error_s), t.late_count,
        t.count, t.watchdog_trips)


def rc_channels(core: FlightCore) -> Any:
    """RC_CHANNELS: the sticks in use on their RC_MAP_* channels, while fresh, else None.

    (:func:`autopilot.manual.stick_pulses`; ``chancount`` the highest mapped channel,
    ``rssi`` 255, unknown.)  Whichever input set them, MANUAL_CONTROL or an RC override.
    """
    st, p = core.state, core.params
    if st.sticks is None or not sticks_fresh(st.sticks_us, core.now_us,
                                             float(p.value("COM_RC_LOSS_T"))):
        return None
    rc_map = [int(p.value(f"RC_MAP_{n}")) for n in ("ROLL", "PITCH", "THROTTLE", "YAW")]
    return _M.MAVLink_rc_channels_message(core.time_boot_ms, max(rc_map),
                                          *stick_pulses(st.sticks, rc_map), 255)


def _finite(value: float) -> float:
    return value if math.isfinite(value) else 0.0
