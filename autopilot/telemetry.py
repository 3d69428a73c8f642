"""Telemetry messages of the autopilot, built from plain values (pure; no I/O, no clock).

Each function returns one pymavlink message object of our dialect; the autopilot decides
when to send it (:mod:`autopilot.streams`).  Units: SI inside, MAVLink's on the wire.
Those of the control step's streams take ``make``: what builds the message from its fields
(None: the pymavlink class; the streams pass the fast codec's
:func:`~mavlink_dialect.fastcodec.payload_packer`, the same frame without the object).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from autopilot import quaternion as quat
from autopilot.modes import FlightMode, base_mode_flags, encode
from mavlink_dialect import mavlink

_M = mavlink
VERSION = (0, 1, 0)
"""Flight software version (major, minor, patch) reported in AUTOPILOT_VERSION."""
FIRMWARE_VERSION_TYPE_OFFICIAL = 255

CAPABILITIES = (_M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | _M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | _M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | _M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | _M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | _M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | _M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | _M.MAV_PROTOCOL_CAPABILITY_FTP)
"""AUTOPILOT_VERSION capabilities: MAVLink 2, byte-wise parameters, MISSION_INT,
COMMAND_INT, SET_ATTITUDE_TARGET; fence and rally (empty) as PX4, so QGroundControl asks
for their counts; MAVLink FTP (the component metadata, read-only)."""

_ZERO28 = (0.0,) * 28
SENSORS = (_M.MAV_SYS_STATUS_SENSOR_3D_GYRO | _M.MAV_SYS_STATUS_AHRS
           | _M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | _M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | _M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)


def flight_sw_version() -> int:
    """``major << 24 | minor << 16 | patch << 8 | type`` as MAVLink packs versions."""
    major, minor, patch = VERSION
    return major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE_OFFICIAL


def heartbeat(mode: FlightMode, *, armed: bool, critical: bool, make: Any = None) -> Any:
    """HEARTBEAT as PX4 sends it: quadrotor, autopilot PX4, PX4 custom mode."""
    if critical:
        status = _M.MAV_STATE_CRITICAL
    else:
        status = _M.MAV_STATE_ACTIVE if armed else _M.MAV_STATE_STANDBY
    return (make or _M.MAVLink_heartbeat_message)(
        _M.MAV_TYPE_QUADROTOR, _M.MAV_AUTOPILOT_PX4, base_mode_flags(mode, armed=armed),
        encode(mode), status, 3)


def autopilot_version(system_id: int) -> Any:
    """AUTOPILOT_VERSION with our capabilities and a non-zero version."""
    zeros8 = [0] * 8
    return _M.MAVLink_autopilot_version_message(
        CAPABILITIES, flight_sw_version(), 0, 0, 1, zeros8, zeros8, zeros8, 0, 0,
        0x4241_0000_0000_0000 | system_id)


def protocol_version() -> Any:
    """PROTOCOL_VERSION: MAVLink 2 (200), minimum 1 (100)."""
    return _M.MAVLink_protocol_version_message(200, 100, 200, [0] * 8, [0] * 8)


def attitude(time_boot_ms: int, q: Sequence[float], omega_rad_s: Sequence[float],
             make: Any = None) -> Any:
    """ATTITUDE (ZYX Euler, rad) of the AHRS attitude."""
    roll, pitch, yaw = quat.euler_zyx(q)
    return (make or _M.MAVLink_attitude_message)(time_boot_ms, roll, pitch, yaw, *omega_rad_s)


def attitude_quaternion(time_boot_ms: int, q: Sequence[float],
                        omega_rad_s: Sequence[float], make: Any = None) -> Any:
    """ATTITUDE_QUATERNION of the AHRS attitude."""
    return (make or _M.MAVLink_attitude_quaternion_message)(time_boot_ms, *q, *omega_rad_s,
                                                            [0.0] * 4)


def attitude_target(time_boot_ms: int, q_ref: Sequence[float], thrust: float,
                    make: Any = None) -> Any:
    """ATTITUDE_TARGET: the reference the law tracked in this step (rates ignored)."""
    return (make or _M.MAVLink_attitude_target_message)(time_boot_ms, 7, list(q_ref), 0.0, 0.0,
                                                        0.0, thrust)


def sys_status(*, load: float, ahrs_healthy: bool, logging: bool | None = None,
               prearm_ok: bool = False, baro: bool | None = None, make: Any = None) -> Any:
    """SYS_STATUS with the loop load (fraction of the period spent computing).

    ``logging``: the flight log (MAV_SYS_STATUS_LOGGING, as PX4): None without one (bit
    absent), True while it writes, False once it failed (present, enabled, not healthy).
    ``prearm_ok``: the pre-arm checks pass (MAV_SYS_STATUS_PREARM_CHECK, always present and
    enabled, healthy when an arming would be accepted: :mod:`autopilot.prearm`).
    ``baro``: the barometer (MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE): None before its first
    sample (absent), then healthy while the height estimate it feeds is valid.
    MAV_SYS_STATUS_GEOFENCE is never present (no fence) and always healthy (never breached):
    MAVProxy's fence module says "fence breach" when that health bit is missing.
    """
    health = SENSORS if ahrs_healthy else SENSORS & ~(_M.MAV_SYS_STATUS_AHRS
                                                      | _M.MAV_SYS_STATUS_SENSOR_3D_GYRO)
    present = SENSORS | _M.MAV_SYS_STATUS_PREARM_CHECK
    health |= _M.MAV_SYS_STATUS_GEOFENCE
    if prearm_ok:
        health |= _M.MAV_SYS_STATUS_PREARM_CHECK
    if logging is not None:
        present |= _M.MAV_SYS_STATUS_LOGGING
    if logging:
        health |= _M.MAV_SYS_STATUS_LOGGING
    if baro is not None:
        present |= _M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    if baro:
        health |= _M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    per_mille = max(0, min(1000, round(load * 1000.0))) if math.isfinite(load) else 0
    return (make or _M.MAVLink_sys_status_message)(present, present, health, per_mille, 65535,
                                                   -1, -1, 0, 0, 0, 0, 0, 0)


def extended_sys_state(landed_state: int, make: Any = None) -> Any:
    """EXTENDED_SYS_STATE: multicopter (no VTOL state), the land detector's landed state."""
    return (make or _M.MAVLink_extended_sys_state_message)(_M.MAV_VTOL_STATE_UNDEFINED,
                                                           landed_state)


def altitude(time_usec: int, height_m: float, home_amsl_m: float, make: Any = None) -> Any:
    """ALTITUDE of the baro height estimate (m, up positive; as PX4 fills it).

    ``altitude_monotonic`` and ``altitude_amsl`` the estimate above mean sea level,
    ``altitude_local`` and ``altitude_relative`` above the local origin, which is home;
    ``altitude_terrain`` and ``bottom_clearance`` NaN (no terrain estimate, no range finder).
    """
    amsl = home_amsl_m + height_m
    return (make or _M.MAVLink_altitude_message)(time_usec, amsl, amsl, height_m, height_m,
                                                 math.nan, math.nan)


def vfr_hud(q: Sequence[float], thrust: float, amsl_m: float, climb_m_s: float,
            make: Any = None) -> Any:
    """VFR_HUD: heading (deg, 0..359) of the AHRS, throttle (%), AMSL altitude, climb (up).

    Air and ground speeds are 0: the vehicle has no horizontal estimate (as PX4 without one).
    """
    heading = round(math.degrees(quat.euler_zyx(q)[2])) % 360
    throttle = round(100.0 * min(max(thrust, 0.0), 1.0)) if math.isfinite(thrust) else 0
    return (make or _M.MAVLink_vfr_hud_message)(0.0, 0.0, heading, throttle, amsl_m, climb_m_s)


def home_position(lat_e7: int, lon_e7: int, alt_mm: int) -> Any:
    """HOME_POSITION at the place the vehicle started."""
    return _M.MAVLink_home_position_message(lat_e7, lon_e7, alt_mm, 0.0, 0.0, 0.0,
                                            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)


def actuator_output_status(time_usec: int, commands: Sequence[float], make: Any = None) -> Any:
    """ACTUATOR_OUTPUT_STATUS: the four normalised motor commands."""
    return (make or _M.MAVLink_actuator_output_status_message)(time_usec, 4,
                                                               [*commands, *_ZERO28])


def servo_output_raw(time_usec: int, commands: Sequence[float]) -> Any:
    """SERVO_OUTPUT_RAW: the motor commands as PWM, 1000 us (off) to 2000 us (full)."""
    pwm = [round(1000 + 1000 * min(max(u, 0.0), 1.0)) for u in commands]
    return _M.MAVLink_servo_output_raw_message(time_usec % 2**32, 0, *pwm, 0, 0, 0, 0)


ESC_COUNT = 4
"""ESCs (motors) of the vehicle: one ESC_STATUS / ESC_INFO (index 0) carries them all."""
_INT32 = 2**31 - 1
_INT16_MAX = 2**15 - 1
_ZERO4_INT = (0,) * ESC_COUNT


def rpm_of(omega_rad_s: float) -> int:
    """A rotor speed (rad/s) in revolutions per minute, rounded (0 if not finite; int32)."""
    if not math.isfinite(omega_rad_s):
        return 0
    return max(-_INT32 - 1, min(_INT32, round(omega_rad_s * 60.0 / (2.0 * math.pi))))


def esc_status(time_usec: int, speeds_rad_s: Sequence[float],
               voltage_v: Sequence[float] = (0.0,) * ESC_COUNT,
               current_a: Sequence[float] = (0.0,) * ESC_COUNT, make: Any = None) -> Any:
    """ESC_STATUS, index 0: each motor's rpm (:func:`rpm_of`), in the vehicle's motor order.

    ``voltage_v`` and ``current_a`` per ESC; 0 by default (the vehicle models no battery).
    """
    return (make or _M.MAVLink_esc_status_message)(
        0, time_usec, [rpm_of(w) for w in speeds_rad_s], list(voltage_v), list(current_a))


def esc_info(time_usec: int, counter: int, failure_flags: Sequence[int] = _ZERO4_INT,
             make: Any = None) -> Any:
    """ESC_INFO, index 0, for the simulated ESCs.

    :data:`ESC_COUNT` ESCs, all online (``info`` bits 0..3), connection type
    ESC_CONNECTION_TYPE_PPM (PX4's simulator leaves it 0), ``counter`` the reports received
    (uint16), ``failure_flags`` per ESC (ESC_FAILURE_FLAGS), no errors, temperature not
    supplied (INT16_MAX: our simulator has no ESC model; PX4's SITL invents one, 20 + 40 |u|
    deg C, and a current and voltage too).
    """
    return (make or _M.MAVLink_esc_info_message)(
        0, time_usec, counter % 2**16, ESC_COUNT, _M.ESC_CONNECTION_TYPE_PPM,
        (1 << ESC_COUNT) - 1, list(failure_flags), [0] * ESC_COUNT, [_INT16_MAX] * ESC_COUNT)


NAMED_VALUES = ("BA_W", "BA_SAT", "BA_FAULT", "BA_KAPPA")
"""NAMED_VALUE_FLOAT names of the law's scalars (all from BA_CONTROLLER_STATUS): Lyapunov
W; the saturated axes (bit i: axis i, as a float); the fault bits; kappa in use."""
DEBUG_VECTS = ("BA_GAMMA", "BA_GUNSAT")
"""DEBUG_VECT names of the law's torques (x, y, z body FRD, N m): the commanded (saturated)
torque gamma, and the law's demand before saturation."""


def named_values(status: Any, make: Any = None) -> list[Any]:
    """NAMED_VALUE_FLOAT messages of a BA_CONTROLLER_STATUS, names :data:`NAMED_VALUES`."""
    t_ms = (status.time_usec // 1000) % 2**32
    values = (status.lyapunov_w, float(status.saturated), float(status.fault), status.kappa)
    mk = make or _M.MAVLink_named_value_float_message
    return [mk(t_ms, name, value) for name, value in zip(_NAMED_VALUES_B, values, strict=True)]


def debug_vects(status: Any, make: Any = None) -> list[Any]:
    """DEBUG_VECT messages of a BA_CONTROLLER_STATUS, names :data:`DEBUG_VECTS`."""
    mk = make or _M.MAVLink_debug_vect_message
    return [mk(name, status.time_usec, *vector)
            for name, vector in zip(_DEBUG_VECTS_B, (status.gamma_nm, status.gamma_unsat_nm),
                                    strict=True)]


_NAMED_VALUES_B = tuple(n.encode() for n in NAMED_VALUES)
_DEBUG_VECTS_B = tuple(n.encode() for n in DEBUG_VECTS)
