"""Telemetry rates of one MAVLink link, as PX4's MAVLink streams (pure; times in us).

Each link has a :class:`StreamTable`: which messages it streams and how often.  The
defaults depend on the kind of link, as PX4's ``MAVLINK_MODE_NORMAL`` (the GCS link, UDP
18570 -> 14550) and ``MAVLINK_MODE_ONBOARD`` (the offboard-API link, 14580 -> 14540).
Source: PX4-Autopilot ``src/modules/mavlink/mavlink_main.cpp``, ``Mavlink::task_main``
(HEARTBEAT 1 Hz on every link) and ``Mavlink::configure_streams_to_default``:

    message                  normal    onboard      source / note
    HEARTBEAT                1 Hz      1 Hz         PX4; fixed (heartbeat protocol)
    SYS_STATUS               1 Hz      5 Hz         PX4
    EXTENDED_SYS_STATE       1 Hz      5 Hz         PX4; landed state of the land detector
    ALTITUDE                 1 Hz      10 Hz        PX4; the baro height estimate
    VFR_HUD                  4 Hz      10 Hz        PX4; AMSL height, climb, throttle
    ATTITUDE                 15 Hz     100 Hz       PX4; 100 Hz > loop rate: every loop
    ATTITUDE_QUATERNION      10 Hz     50 Hz        PX4
    ATTITUDE_TARGET          2 Hz      10 Hz        PX4
    HOME_POSITION            0.5 Hz    0.5 Hz       PX4
    CURRENT_MODE             0.5 Hz    0.5 Hz       PX4; also sent on every mode change
    RC_CHANNELS              5 Hz      20 Hz        PX4; the sticks in use, while fresh
    SERVO_OUTPUT_RAW         1 Hz      10 Hz        PX4 (its SERVO_OUTPUT_RAW_0 stream)
    ACTUATOR_OUTPUT_STATUS   1 Hz      10 Hz        ours, as SERVO_OUTPUT_RAW (PX4: off)
    ESC_INFO                 1 Hz      10 Hz        PX4; 4 ESCs online, the reports counted
    ESC_STATUS               1 Hz      10 Hz        PX4; rpm of the simulator's rotor speeds
    BA_CONTROLLER_STATUS     10 Hz     20 Hz        ours: the law's torques, Lyapunov W
    NAMED_VALUE_FLOAT        1 Hz      10 Hz        PX4's debug-stream rates; W, saturation
                                                    flags, fault bits, kappa (4 names each)
    DEBUG_VECT               1 Hz      10 Hz        PX4's debug-stream rates; torques gamma
                                                    and gamma_unsat (2 names each)
    HIL_STATE_QUATERNION     off       off          ours: SITL ground truth, on request
    TIMESYNC                 off       off          PX4 sends 10 Hz on onboard; we answer only
    SYSTEM_TIME              off       1 Hz         PX4
    STATUSTEXT               20 Hz     20 Hz        PX4; sent as events occur while enabled

ESC_INFO and ESC_STATUS (PX4's ``streams_mode_normal`` and ``streams_mode_onboard`` in
``mavlink_main.cpp``) carry the simulator's rotor speeds (NAMED_VALUE_FLOAT ``ROT1_RAD_S``
.., every 8 periods, about 9.5 Hz): at 10 Hz about one send in twenty repeats the report
before it (same ``time_usec`` and ``counter``), where PX4 waits for a new one.

LOCAL_POSITION_NED (PX4: 1 Hz, 30 Hz) is not streamed: the vehicle has a height estimate
but no horizontal one, and PX4 itself sends it only with a valid xy estimate.

Messages go out in table order, ground truth first, so that a ground station can group
each control period's messages behind its HIL_STATE_QUATERNION.

MAVSDK's ``attitude_euler`` and ``attitude_quaternion`` streams come from ATTITUDE and
ATTITUDE_QUATERNION respectively, so both are on on both links.  A rate above the control
loop's (76 Hz) means "every loop": messages are only built once per control step.

MAV_CMD_SET_MESSAGE_INTERVAL (:meth:`StreamTable.set_interval`): param2 ``< 0`` disables
(the spec says -1; PX4 takes any negative), ``0`` restores the default, ``> 0`` is the
interval (us).  Results: ``MAV_RESULT_ACCEPTED``; ``MAV_RESULT_DENIED`` for a message this
link cannot stream (unknown id, or one the autopilot does not produce), for HEARTBEAT (its
rate is fixed, as in PX4), and for NaN / non-integral ids or NaN / out-of-int32 intervals
("supported command, invalid parameter": retrying will not work).  PX4 answers the same
cases with MAV_RESULT_FAILED; both are errors to MAVSDK and QGroundControl.

MESSAGE_INTERVAL (:meth:`StreamTable.interval_us`): ``-1`` disabled, ``0`` not available
(a message the link cannot stream), else the interval at which it is really sent: never
less than the loop period.

Scheduling (:meth:`StreamTable.due`, called once per control step): a stream whose
interval is at most the loop period is sent at every call.  Slower streams are sent at the
first call at or after ``next - loop/2``, then ``next`` advances by exactly one interval:
the tolerance of half a loop absorbs jitter, and because the schedule is phase-locked
(not restarted from the actual send time, as PX4's ``elapsed >= interval - loop/2`` rule
does) the average rate is the requested one instead of being quantised to whole loops
(10 Hz at 76 Hz would otherwise give 9.5 Hz).  After a stall of half an interval or more,
or when time goes backwards, the schedule restarts from now instead of sending a burst.

NAMED_VALUE_FLOAT and DEBUG_VECT carry BA_CONTROLLER_STATUS's contents under names
(:data:`autopilot.telemetry.NAMED_VALUES`, :data:`autopilot.telemetry.DEBUG_VECTS`) for tools
without our dialect (QGroundControl's MAVLink Inspector, MAVProxy's ``graph``,
``mavlogdump.py``): each time the stream is due, every name goes out (one message each).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import StrEnum

from mavlink_dialect import mavlink
from mavlink_dialect.params_wire import as_integer

EVERY_LOOP = math.inf
"""Rate (Hz) meaning "every control step"."""
OFF = 0.0
"""Rate (Hz) meaning "not streamed"."""
DISABLED = -1
"""Interval (us) of a disabled stream, as MESSAGE_INTERVAL reports it."""
NOT_AVAILABLE = 0
"""Interval (us) MESSAGE_INTERVAL reports for a message the link cannot stream."""

_INT32_MAX = 2**31 - 1
_MSG_ID_MAX = 2**24 - 1


class LinkKind(StrEnum):
    """Kinds of link, after PX4's MAVLink modes."""

    NORMAL = "normal"
    ONBOARD = "onboard"


_M = mavlink
# (message id, normal Hz, onboard Hz); see the module docstring for the sources.
_DEFAULTS: tuple[tuple[int, float, float], ...] = (
    (_M.MAVLINK_MSG_ID_HEARTBEAT, 1.0, 1.0),
    (_M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, OFF, OFF),
    (_M.MAVLINK_MSG_ID_SYS_STATUS, 1.0, 5.0),
    (_M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0, 5.0),
    (_M.MAVLINK_MSG_ID_ALTITUDE, 1.0, 10.0),
    (_M.MAVLINK_MSG_ID_VFR_HUD, 4.0, 10.0),
    (_M.MAVLINK_MSG_ID_ATTITUDE, 15.0, 100.0),
    (_M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 10.0, 50.0),
    (_M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 2.0, 10.0),
    (_M.MAVLINK_MSG_ID_HOME_POSITION, 0.5, 0.5),
    (_M.MAVLINK_MSG_ID_CURRENT_MODE, 0.5, 0.5),
    (_M.MAVLINK_MSG_ID_RC_CHANNELS, 5.0, 20.0),
    (_M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 1.0, 10.0),
    (_M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 1.0, 10.0),
    (_M.MAVLINK_MSG_ID_ESC_INFO, 1.0, 10.0),
    (_M.MAVLINK_MSG_ID_ESC_STATUS, 1.0, 10.0),
    (_M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS, 10.0, 20.0),
    (_M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 1.0, 10.0),
    (_M.MAVLINK_MSG_ID_DEBUG_VECT, 1.0, 10.0),
    (_M.MAVLINK_MSG_ID_TIMESYNC, OFF, OFF),
    (_M.MAVLINK_MSG_ID_SYSTEM_TIME, OFF, 1.0),
    (_M.MAVLINK_MSG_ID_STATUSTEXT, 20.0, 20.0),
)
FIXED_RATE: frozenset[int] = frozenset({_M.MAVLINK_MSG_ID_HEARTBEAT})
"""Messages whose rate SET_MESSAGE_INTERVAL may not change."""


def default_rates_hz(kind: LinkKind | str) -> dict[int, float]:
    """Default rate (Hz) of every message a link of ``kind`` can stream, in table order."""
    column = 1 if LinkKind(kind) is LinkKind.NORMAL else 2
    return {row[0]: row[column] for row in _DEFAULTS}


def _interval_from_hz(hz: float, loop_period_us: int) -> int:
    """Interval (us) for a rate: DISABLED for 0, the loop period for EVERY_LOOP."""
    if not hz > 0.0:
        return DISABLED
    if math.isinf(hz):
        return loop_period_us
    return max(1, round(1e6 / hz))


class StreamTable:
    """Which messages one link streams, at what interval, and when each is due.

    Args:
        kind: ``"normal"`` (GCS link) or ``"onboard"`` (offboard-API link).
        loop_period_us: control loop period (us); the scheduler's time quantum.
        rates_hz: overrides of (or additions to) the defaults, message id -> Hz
            (:data:`OFF`, :data:`EVERY_LOOP` or a rate).

    """

    def __init__(self, kind: LinkKind | str = LinkKind.NORMAL, *, loop_period_us: int,
                 rates_hz: Mapping[int, float] | None = None) -> None:
        if loop_period_us <= 0:
            raise ValueError(f"loop period must be > 0 us, got {loop_period_us}")
        self.kind = LinkKind(kind)
        self.loop_period_us = int(loop_period_us)
        rates = default_rates_hz(self.kind)
        rates.update(rates_hz or {})
        self._default_us = {m: _interval_from_hz(hz, self.loop_period_us)
                            for m, hz in rates.items()}
        self._interval_us = dict(self._default_us)
        self._next_us: dict[int, int] = {}
        self._last_us: dict[int, int] = {}
        self._enabled: list[int] = []
        self._every_loop: list[int] = []  # the enabled streams sent at every step
        self._quiet_until: int | None = None  # no timed stream is due before this
        self._quiet_from = 0
        self._reindex()

    def _reindex(self) -> None:
        """Refresh the list of enabled streams (after a change of interval)."""
        self._enabled = [m for m, i in self._interval_us.items() if i != DISABLED]
        self._every_loop = [m for m in self._enabled
                            if self._interval_us[m] <= self.loop_period_us]
        self._quiet_until = None

    # ------------------------------------------------------------------ configuration
    def supports(self, msg_id: int) -> bool:
        """True when this link can stream ``msg_id``."""
        return msg_id in self._default_us

    def set_interval(self, msg_id: float, interval_us: float) -> int:
        """Apply MAV_CMD_SET_MESSAGE_INTERVAL (param1, param2); return the MAV_RESULT.

        See the module docstring for the semantics and the result codes.
        """
        mid = as_integer(msg_id)
        if mid is None or not 0 <= mid <= _MSG_ID_MAX or mid not in self._default_us \
                or mid in FIXED_RATE:
            return mavlink.MAV_RESULT_DENIED
        if not isinstance(interval_us, int | float) or math.isnan(interval_us):
            return mavlink.MAV_RESULT_DENIED
        if interval_us < 0:
            new = DISABLED
        elif interval_us == 0:
            new = self._default_us[mid]
        elif interval_us > _INT32_MAX:
            return mavlink.MAV_RESULT_DENIED
        else:
            new = max(1, round(interval_us))
        self._interval_us[mid] = new
        self._next_us.pop(mid, None)
        self._last_us.pop(mid, None)
        self._reindex()
        return mavlink.MAV_RESULT_ACCEPTED

    def set_rate_hz(self, msg_id: int, hz: float) -> int:
        """Set a rate in Hz (:data:`OFF`, :data:`EVERY_LOOP` or a rate); MAV_RESULT."""
        if not isinstance(hz, int | float) or math.isnan(hz):
            return mavlink.MAV_RESULT_DENIED
        interval = _interval_from_hz(hz, self.loop_period_us)
        return self.set_interval(msg_id, float(interval))

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's ``interval_us`` for ``msg_id``.

        -1 disabled, 0 not available, else the interval it is really sent at (at least the
        loop period).
        """
        interval = self._interval_us.get(msg_id)
        if interval is None:
            return NOT_AVAILABLE
        if interval == DISABLED:
            return DISABLED
        return max(interval, self.loop_period_us)

    def default_interval_us(self, msg_id: int) -> int:
        """The default interval of ``msg_id`` (same conventions as :meth:`interval_us`)."""
        interval = self._default_us.get(msg_id)
        if interval is None:
            return NOT_AVAILABLE
        return DISABLED if interval == DISABLED else max(interval, self.loop_period_us)

    def streamed(self) -> list[tuple[int, int]]:
        """``(msg_id, interval_us)`` of every enabled stream, in table order."""
        return [(m, self.interval_us(m)) for m, i in self._interval_us.items()
                if i != DISABLED]

    # ------------------------------------------------------------------ scheduling
    def due(self, msg_id: int, now_us: int) -> bool:
        """True when ``msg_id`` should be sent now; a True is recorded as a send."""
        interval = self._interval_us.get(msg_id, DISABLED)
        if interval == DISABLED:
            return False
        next_us = self._next_us.get(msg_id)
        last_us = self._last_us.get(msg_id)
        if interval <= self.loop_period_us:
            pass  # every loop: each call is one control step
        elif next_us is None or last_us is None or now_us < last_us:
            self._next_us[msg_id] = now_us + interval
        elif now_us >= next_us - self.loop_period_us // 2:
            late = now_us - next_us
            self._next_us[msg_id] = next_us + interval if 2 * late < interval \
                else now_us + interval
        else:
            return False
        self._last_us[msg_id] = now_us
        return True

    def due_all(self, now_us: int) -> list[int]:
        """Every message due now (each recorded as sent), in table order.

        Equivalent to :meth:`due` on every enabled stream; between two sends of the timed
        (slower than the loop) streams only the every-loop ones are looked at.
        """
        loop = self.loop_period_us
        quiet = self._quiet_until
        if quiet is not None and self._quiet_from <= now_us < quiet:
            out = self._every_loop
            last = self._last_us
            for m in out:
                last[m] = now_us
            return out[:]
        # :meth:`due` on each enabled stream, inlined (this runs at every control step).
        half = loop // 2
        intervals, nexts, lasts = self._interval_us, self._next_us, self._last_us
        out: list[int] = []
        quiet = None  # the earliest time a timed stream can be due again: next - loop/2
        for m in self._enabled:
            interval = intervals[m]
            if interval > loop:
                next_us = nexts.get(m)
                last_us = lasts.get(m)
                if next_us is None or last_us is None or now_us < last_us:
                    next_us = now_us + interval
                elif now_us >= next_us - half:
                    next_us = next_us + interval if 2 * (now_us - next_us) < interval \
                        else now_us + interval
                else:
                    if quiet is None or next_us - half < quiet:
                        quiet = next_us - half
                    continue
                nexts[m] = next_us
                if quiet is None or next_us - half < quiet:
                    quiet = next_us - half
            lasts[m] = now_us
            out.append(m)
        self._quiet_until = quiet
        self._quiet_from = now_us
        return out

    def restart(self) -> None:
        """Forget every send: each enabled stream is due at its next :meth:`due`."""
        self._next_us.clear()
        self._last_us.clear()
        self._quiet_until = None
