"""Flight modes, as PX4 reports and accepts them, and the state machine between them.

PX4 custom mode (``src/modules/commander/px4_custom_mode.h``, ``union px4_custom_mode``:
``uint16 reserved; uint8 main_mode; uint8 sub_mode``)::

    custom_mode = main_mode << 16 | sub_mode << 24

Main modes: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7,
RATTITUDE 8 (legacy), SIMPLE 9 (reserved), TERMINATION 10, ALTITUDE_CRUISE 11.  AUTO sub
modes: READY 1, TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6, (7 reserved, was RTGS),
FOLLOW_TARGET 8, PRECLAND 9, VTOL_TAKEOFF 10, EXTERNAL1..8 11..18.

What this vehicle flies (attitude control, a baro height estimate, no horizontal one):

- ``STABILIZED`` (main 7): with fresh sticks (MANUAL_CONTROL or RC_CHANNELS_OVERRIDE
  younger than ``COM_RC_LOSS_T``) the attitude and the direct thrust of the sticks
  (:func:`autopilot.manual.manual_setpoint`); with no sticks ever received, level with the
  heading it had at entry at ``MPC_THR_HOVER``.
- ``ALTCTL`` (main 2, "Altitude"): the attitude of the sticks; the throttle stick is a
  climb rate (``MPC_Z_VEL_MAX_UP`` / ``MPC_Z_VEL_MAX_DN`` at full travel) and the vertical
  controller (:mod:`autopilot.vertical`) holds the height with the stick in its
  ``MPC_HOLD_DZ`` deadzone; no sticks: level, height held.  Entry needs a height estimate
  (a barometer: HIL_SENSOR) and is TEMPORARILY_REJECTED without one, as PX4 refuses
  ALTCTL without a local altitude; if the estimate is lost in ALTCTL the vehicle falls back
  to STABILIZED (with a STATUSTEXT).
- Stick loss (STABILIZED, ALTCTL: sticks were fresh and are now older than
  ``COM_RC_LOSS_T``): level with the held heading and the height held (the hover thrust
  without a height estimate), a STATUSTEXT on loss and on regain; after
  :data:`RC_LOSS_LAND_DELAY_S` (PX4's ``COM_FAIL_ACT_T`` default, the hold before the
  failsafe action) a descent at ``MPC_LAND_SPEED`` (``NAV_RCL_ACT``'s Return, which
  without a position estimate is PX4's Land), and the vehicle disarms once the land
  detector reports it on the ground (PX4's ``COM_DISARM_LAND``).
- ``OFFBOARD`` (main 6): tracks SET_ATTITUDE_TARGET.  Entry needs setpoints already
  streaming (the last one received within ``COM_OF_LOSS_T``), as PX4; without a setpoint
  for that long the vehicle falls back to STABILIZED (PX4 falls back per COM_OBL_RC_ACT,
  whose position-mode default this vehicle cannot fly).  The thrust is the setpoint's
  (PX4's meaning); with the thrust-ignore bit of ``type_mask``
  (ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE, 64) set the vertical controller holds the
  height instead: the height estimated at the step where OFFBOARD-with-the-bit starts (the
  entry into OFFBOARD with the bit set, or the bit's first setpoint while in OFFBOARD); a
  setpoint without the bit ends the hold, the next one with it locks the height anew.
  Such setpoints are rejected (STATUSTEXT) without a height estimate.
- ``HOLD`` (AUTO.LOITER, main 4 sub 3): with no position control it holds level with the
  heading at entry, and its height with the vertical controller when there is a height
  estimate (else at ``MPC_THR_HOVER``, as STABILIZED), but is reported as AUTO.LOITER, so
  that QGroundControl's and MAVSDK's "hold" see the mode they asked for.

COMMAND_ACK results for a mode request (MAVLink ``MAV_RESULT`` semantics):

- ``MAV_RESULT_ACCEPTED``: the vehicle is in the requested mode (also when it already was).
- ``MAV_RESULT_DENIED``: the command is understood but its parameters name a mode this
  vehicle will never fly (POSCTL, AUTO.MISSION...), no mode at all (main mode 0, or a base
  mode naming none) or unreadable numbers.  "Retrying the same command and parameters will
  not work."  PX4 answers every refused transition with TEMPORARILY_REJECTED, and a request
  naming no mode with a silent ACCEPTED; DENIED is the more exact answer to both.
- ``MAV_RESULT_TEMPORARILY_REJECTED``: OFFBOARD without a setpoint stream, ALTCTL without
  a height estimate: retrying once setpoints (baro samples) flow will work (PX4's answer
  too).
- ``MAV_RESULT_UNSUPPORTED`` is never returned here: it means the *command* is unknown,
  and MAV_CMD_DO_SET_MODE is known.

A base mode without ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` is read as PX4's commander reads
it: AUTO_ENABLED is AUTO.MISSION; MANUAL_INPUT_ENABLED with GUIDED_ENABLED is POSCTL, with
STABILIZE_ENABLED STABILIZED, alone MANUAL (so ``MAV_MODE_STABILIZE_ARMED``, 208, is
STABILIZED: MAVProxy's ``mode 208``, whose N lands in param1 with main mode 0).

The SET_MODE message (QGroundControl's way of changing a PX4 mode) has no ACK of its own;
PX4 answers it with a COMMAND_ACK for MAV_CMD_DO_SET_MODE, and so may the caller.
"""

from __future__ import annotations

import math
from enum import Enum, IntEnum
from typing import NamedTuple

from autopilot import quaternion as quat
from mavlink_dialect import mavlink

DEFAULT_OFFBOARD_TIMEOUT_US = 500_000
RC_LOSS_LAND_DELAY_S = 5.0
"""After a stick loss, the height is held this long before the descent (PX4's
``COM_FAIL_ACT_T`` default: time for the pilot to regain the link)."""
MANUAL_MODES = frozenset({"stabilized", "altctl"})
"""The values of the modes flown with the sticks."""


class MainMode(IntEnum):
    """PX4 custom main modes (``PX4_CUSTOM_MAIN_MODE``)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8
    SIMPLE = 9
    TERMINATION = 10
    ALTITUDE_CRUISE = 11


class AutoSubMode(IntEnum):
    """PX4 AUTO sub modes (``PX4_CUSTOM_SUB_MODE_AUTO``)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RESERVED = 7
    FOLLOW_TARGET = 8
    PRECLAND = 9
    VTOL_TAKEOFF = 10


class FlightMode(Enum):
    """The modes this vehicle flies; the value is the CLI name."""

    STABILIZED = "stabilized"
    ALTCTL = "altctl"
    OFFBOARD = "offboard"
    HOLD = "hold"

    @property
    def main_mode(self) -> MainMode:
        """PX4 main mode reported for this mode."""
        return _PX4_MODE[self][0]

    @property
    def sub_mode(self) -> int:
        """PX4 sub mode reported for this mode (0: none)."""
        return _PX4_MODE[self][1]

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT ``custom_mode`` of this mode."""
        return encode(self)

    @property
    def px4_name(self) -> str:
        """PX4's name of the mode, e.g. ``AUTO.LOITER``."""
        main, sub = _PX4_MODE[self]
        return f"{main.name}.{AutoSubMode(sub).name}" if sub else main.name


_PX4_MODE: dict[FlightMode, tuple[MainMode, int]] = {
    FlightMode.STABILIZED: (MainMode.STABILIZED, 0),
    FlightMode.ALTCTL: (MainMode.ALTCTL, 0),
    FlightMode.OFFBOARD: (MainMode.OFFBOARD, 0),
    FlightMode.HOLD: (MainMode.AUTO, AutoSubMode.LOITER),
}

_WHY_NOT_MAIN: dict[MainMode, str] = {
    MainMode.MANUAL: "a multicopter flies its sticks in STABILIZED (main mode 7)",
    MainMode.POSCTL: "no position control",
    MainMode.ACRO: "the bounded law tracks attitude, not rates",
    MainMode.RATTITUDE: "the bounded law tracks attitude, not rates",
    MainMode.SIMPLE: "no position control",
    MainMode.TERMINATION: "flight termination is not implemented",
    MainMode.ALTITUDE_CRUISE: "no altitude cruise; ALTCTL (main mode 2) holds the height",
}


def encode(mode: FlightMode) -> int:
    """PX4 ``custom_mode`` of ``mode``: ``main_mode << 16 | sub_mode << 24``."""
    main, sub = _PX4_MODE[mode]
    return int(main) << 16 | sub << 24


def split_custom_mode(custom_mode: int) -> tuple[int, int]:
    """``(main_mode, sub_mode)`` of a PX4 ``custom_mode``."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def decode(custom_mode: int) -> FlightMode | None:
    """The mode whose ``custom_mode`` this is, None if not one of ours.

    As PX4, the sub mode only matters for AUTO: STABILIZED and OFFBOARD ignore it.
    """
    main, sub = split_custom_mode(custom_mode)
    return _mode_of(main, sub)


def _mode_of(main: int, sub: int) -> FlightMode | None:
    if main == MainMode.STABILIZED:
        return FlightMode.STABILIZED
    if main == MainMode.ALTCTL:
        return FlightMode.ALTCTL
    if main == MainMode.OFFBOARD:
        return FlightMode.OFFBOARD
    if main == MainMode.AUTO and sub == AutoSubMode.LOITER:
        return FlightMode.HOLD
    return None


def describe(main: int, sub: int) -> str:
    """PX4's name of a main/sub mode pair, e.g. ``AUTO.MISSION``, ``main mode 42``."""
    try:
        main_name = MainMode(main).name
    except ValueError:
        return f"main mode {main}"
    if main != MainMode.AUTO or sub == 0:
        return main_name
    try:
        return f"AUTO.{AutoSubMode(sub).name}"
    except ValueError:
        return f"AUTO sub mode {sub}"


def base_mode_flags(mode: FlightMode, *, armed: bool) -> int:
    """HEARTBEAT ``base_mode`` as PX4 reports it for ``mode`` (multicopter).

    CUSTOM_MODE_ENABLED always; STABILIZED and ALTCTL add MANUAL_INPUT | STABILIZE;
    OFFBOARD and AUTO modes add AUTO | GUIDED | STABILIZE; SAFETY_ARMED when armed.
    """
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if mode in (FlightMode.STABILIZED, FlightMode.ALTCTL):
        flags |= (mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                  | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
    else:
        flags |= (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                  | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


# ----------------------------------------------------------------------------- names (CLI)
MODE_NAMES: tuple[str, ...] = tuple(m.value for m in FlightMode)


def parse_mode_name(text: str) -> FlightMode:
    """The mode named ``text`` (case-insensitive); ``ValueError`` listing the names."""
    try:
        return FlightMode(text.strip().lower())
    except ValueError:
        raise ValueError(f"unknown flight mode {text!r}; choose one of "
                         f"{', '.join(MODE_NAMES)}") from None


# ----------------------------------------------------------------------------- requests
class ModeRequest(NamedTuple):
    """A mode request read from a command: the mode, or why not and the result to ACK."""

    mode: FlightMode | None
    reason: str | None
    result: int


def _denied(reason: str) -> ModeRequest:
    return ModeRequest(None, reason, mavlink.MAV_RESULT_DENIED)


def _small_uint(value: float) -> int | None:
    """``value`` as an int in 0..255 if it is integral (PX4 reads these as uint8)."""
    if not math.isfinite(value) or not float(value).is_integer() or not 0 <= value <= 255:
        return None
    return int(value)


def _request(main: int, sub: int) -> ModeRequest:
    mode = _mode_of(main, sub)
    if mode is not None:
        return ModeRequest(mode, None, mavlink.MAV_RESULT_ACCEPTED)
    name = describe(main, sub)
    if main == MainMode.AUTO:
        why = "no position control" if sub else "no position control (AUTO means AUTO.MISSION)"
        return _denied(f"{name} is not supported: {why}; AUTO.LOITER is (hold)")
    try:
        why = _WHY_NOT_MAIN[MainMode(main)]
    except (ValueError, KeyError):
        return _denied(f"unknown PX4 {name}")
    return _denied(f"{name} is not supported: {why}")


def _from_base_mode(base: int, what: str) -> ModeRequest:
    """A base mode without CUSTOM_MODE_ENABLED, as PX4's commander reads it (module doc)."""
    f = mavlink
    if base & f.MAV_MODE_FLAG_AUTO_ENABLED:
        main, sub = MainMode.AUTO, int(AutoSubMode.MISSION)
    elif base & f.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
        main = (MainMode.POSCTL if base & f.MAV_MODE_FLAG_GUIDED_ENABLED
                else MainMode.STABILIZED if base & f.MAV_MODE_FLAG_STABILIZE_ENABLED
                else MainMode.MANUAL)
        sub = 0
    else:
        return _denied(f"{what}: base mode {base} names no mode: set "
                       "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and a PX4 main mode")
    request = _request(main, sub)
    if request.mode is not None:
        return request
    return _denied(f"{what}: base mode {base} without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: "
                   f"{request.reason}")


def from_do_set_mode(param1: float, param2: float, param3: float) -> ModeRequest:
    """Read MAV_CMD_DO_SET_MODE (176): p1 base mode flags, p2 main mode, p3 sub mode.

    With ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` in ``param1`` the main and sub modes name
    the mode, else the base mode does, as PX4 reads it; either way the other flags are
    ignored, as arming is a separate command (208, STABILIZE_ARMED, does not arm).  NaN
    means unset: a NaN ``param3`` is sub mode 0, a NaN ``param1`` or ``param2`` is refused.
    """
    base = _small_uint(param1)
    if base is None:
        return _denied(f"DO_SET_MODE: base mode {param1!r} is not a flag set")
    if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return _from_base_mode(base, "DO_SET_MODE")
    main = _small_uint(param2)
    if main is None:
        return _denied(f"DO_SET_MODE: main mode {param2!r} is not a PX4 main mode")
    if main == 0:  # e.g. MAVProxy's "mode 7": its number lands in param1
        return _denied(f"DO_SET_MODE: no PX4 main mode in param2 (0); param1 {base} holds "
                       "the base mode flags: param1 1 with param2 7 is STABILIZED")
    sub = 0 if math.isnan(param3) else _small_uint(param3)
    if sub is None:
        return _denied(f"DO_SET_MODE: sub mode {param3!r} is not a PX4 sub mode")
    return _request(main, sub)


def from_set_mode(base_mode: int, custom_mode: int) -> ModeRequest:
    """Read a SET_MODE message (what QGroundControl sends to PX4), as DO_SET_MODE."""
    if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return _from_base_mode(base_mode, "SET_MODE")
    return _request(*split_custom_mode(custom_mode))


# ----------------------------------------------------------------------------- state machine
class Transition(NamedTuple):
    """Outcome of :meth:`ModeManager.request`; ``result`` is the MAV_RESULT to ACK."""

    accepted: bool
    reason: str | None

    @property
    def result(self) -> int:
        """MAV_RESULT_ACCEPTED, or TEMPORARILY_REJECTED (no offboard setpoint stream)."""
        return mavlink.MAV_RESULT_ACCEPTED if self.accepted \
            else mavlink.MAV_RESULT_TEMPORARILY_REJECTED


class ModeManager:
    """The current flight mode and the attitude reference it implies (pure; times in us).

    Initial mode STABILIZED, holding level with heading north until :meth:`capture_heading`
    or a mode change captures the vehicle's heading.
    """

    def __init__(self, *, offboard_timeout_us: int = DEFAULT_OFFBOARD_TIMEOUT_US,
                 initial_q: quat.Quat = quat.IDENTITY) -> None:
        self.mode = FlightMode.STABILIZED
        self.offboard_timeout_us = int(offboard_timeout_us)
        self.hold_q: quat.Quat = quat.IDENTITY
        self.yaw_sp_rad = 0.0
        """The heading setpoint (rad) of the stick modes: the hold heading, then integrated."""
        self.intended: FlightMode | None = None
        """The mode last granted to a request (None before any, and after a reset): it
        differs from :attr:`mode` after a failsafe, as CURRENT_MODE's
        ``intended_custom_mode`` reports."""
        self.capture_heading(initial_q)

    def set_offboard_timeout_s(self, seconds: float) -> None:
        """Set the offboard loss timeout from ``COM_OF_LOSS_T`` (s)."""
        self.offboard_timeout_us = round(seconds * 1e6)

    def capture_heading(self, current_q: quat.Quat) -> None:
        """Hold level with the heading of ``current_q`` (e.g. at arming).

        A zero, NaN or infinite quaternion keeps the previous hold attitude.
        """
        q = quat.normalized(current_q)
        if q is not None:
            self.hold_q = quat.level_with_heading(q)
            self.yaw_sp_rad = quat.euler_zyx(self.hold_q)[2]

    def hold_heading(self, yaw_rad: float) -> None:
        """Hold level with heading ``yaw_rad`` (the sticks' integrated heading setpoint)."""
        self.yaw_sp_rad = yaw_rad
        self.hold_q = (math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad))

    def setpoint_fresh(self, now_us: int, last_setpoint_us: int | None) -> bool:
        """True when a setpoint arrived within the offboard timeout of ``now_us``.

        A setpoint time after ``now_us`` (the clock went backwards) is not fresh.
        """
        if last_setpoint_us is None:
            return False
        age = now_us - last_setpoint_us
        return 0 <= age <= self.offboard_timeout_us

    def request(self, mode: FlightMode, now_us: int, last_setpoint_us: int | None,
                current_q: quat.Quat, *, height_valid: bool = False) -> Transition:
        """Switch to ``mode`` if allowed; requesting the current mode changes nothing.

        OFFBOARD needs a setpoint stream (:meth:`setpoint_fresh`), ALTCTL a height estimate
        (``height_valid``); STABILIZED, ALTCTL and HOLD capture the heading of ``current_q``.
        """
        if mode is self.mode:
            self.intended = mode  # what the user asked for and got (CURRENT_MODE)
            return Transition(True, None)
        if mode is FlightMode.OFFBOARD and not self.setpoint_fresh(now_us, last_setpoint_us):
            return Transition(False, "OFFBOARD needs SET_ATTITUDE_TARGET streaming first "
                                     f"(none in the last {self.offboard_timeout_us / 1e6:g} s)")
        if mode is FlightMode.ALTCTL and not height_valid:
            return Transition(False, "ALTCTL needs a height estimate: no barometer data "
                                     "(HIL_SENSOR) from the simulator")
        if mode is not FlightMode.OFFBOARD:
            self.capture_heading(current_q)
        self.mode = self.intended = mode
        return Transition(True, None)

    def tick(self, now_us: int, last_setpoint_us: int | None,
             current_q: quat.Quat, *, height_valid: bool = True) -> str | None:
        """Once per loop: fall back to STABILIZED when the mode cannot go on.

        In OFFBOARD without a fresh setpoint, in ALTCTL without a height estimate.
        Returns the text for a STATUSTEXT when it falls back, else None.
        """
        if self.mode is FlightMode.ALTCTL and not height_valid:
            self.capture_heading(current_q)
            self.mode = FlightMode.STABILIZED
            return "height estimate lost (no barometer data): STABILIZED"
        if self.mode is not FlightMode.OFFBOARD or self.setpoint_fresh(now_us, last_setpoint_us):
            return None
        self.capture_heading(current_q)
        self.mode = FlightMode.STABILIZED
        return (f"offboard setpoints lost for {self.offboard_timeout_us / 1e6:g} s: "
                "STABILIZED")

    def reference(self, offboard_q: quat.Quat, offboard_thrust: float,
                  hold_thrust: float) -> tuple[quat.Quat, float]:
        """What the law tracks: the offboard target in OFFBOARD, else :attr:`hold_q`.

        Returns ``(q_ref, thrust)``: the offboard attitude and thrust (0..1) in OFFBOARD,
        else the hold attitude with ``hold_thrust`` (the hover thrust).
        """
        if self.mode is FlightMode.OFFBOARD:
            return offboard_q, offboard_thrust
        return self.hold_q, hold_thrust
