"""Issue 11's acceptance across the parts, over MAVLink only: a ground station and the truth.

Real lockstep stacks (:class:`live_stack.LiveStack`: ``sitl serve`` and the autopilot as
processes).  The ground station here is a plain UDP socket with our dialect's codec
(:class:`Station`): it speaks what QGroundControl speaks (HEARTBEAT, SET_MODE, COMMAND_LONG,
PARAM_REQUEST_READ/PARAM_SET, MANUAL_CONTROL, SET_ATTITUDE_TARGET) and judges the flight on
the simulator's ground truth, HIL_STATE_QUATERNION, which the autopilot forwards on request
(SET_MESSAGE_INTERVAL, every loop).  Nothing of ours is imported but the dialect, the
quaternion helpers and the settle band of the flight summaries.

Simulated time.  In lockstep simulated time runs some 30 times faster than the wall clock,
and the ground station is not part of the lockstep: it sends its sticks and setpoints on
*simulated* time (every :data:`STICK_PERIOD_US` of the HIL_STATE_QUATERNION times it has
heard), and a test whose subject is not the loss of those streams raises the loss timeouts
(``COM_RC_LOSS_T``, ``COM_OF_LOSS_T``) so that a test process held up by a busy machine is
not a stick loss (0.5 s of simulated time is about 15 ms of wall time).  The times of what
the autopilot received are read from its flight log; the time of a message it sent is the
simulated time of the HIL_STATE_QUATERNION before it on the link (one link keeps the order).

One stack serves the tests of :class:`TestOneStack`, each from a ``MAV_CMD_BA_SIM_RESET``
to the start's state (issue 11: many flights on one stack, no restart); the test stand and
the height-0 telemetry each have their own stack.
"""

from __future__ import annotations

import bisect
import math
import operator
import re
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
from live_stack import LiveStack

from autopilot import atmosphere
from autopilot import quaternion as quat
from mavlink_dialect import mavlink
from mavlink_dialect.constants import HOME_ALT_MM, SIM_COMPONENT_ID
from mavlink_dialect.links import make_codec
from mavlink_dialect.statustext import StatusTextAssembler
from mavlink_dialect.tlog import read_tlog
from sitl.metrics import SETTLE_BAND_DEG  # "settled": within 5 deg, as the summaries say

pytestmark = pytest.mark.timeout(120)

_M = mavlink
RESET = _M.MAV_CMD_BA_SIM_RESET  # 61001, our dialect
STABILIZED, ALTCTL, OFFBOARD = 7, 2, 6  # PX4 custom main modes
STICK_PERIOD_US = 40_000  # 25 Hz of simulated time: QGroundControl's joystick rate
SETPOINT_PERIOD_US = 50_000  # 20 Hz of simulated time
HEARTBEAT_PERIOD_S = 1.0
RC_LOSS_LONG_S = 35.0  # PX4's maximum COM_RC_LOSS_T: sticks are never lost by accident
OF_LOSS_LONG_S = 60.0  # the table's maximum COM_OF_LOSS_T (as gcs fly in lockstep)
IGNORE_RATES = (_M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE  # type_mask 7
                | _M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | _M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
THRUST_IGNORE = _M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64, bit 6
WAIT_S = 30.0  # wall-clock failsafe of every wait (never an assertion on speed)
EVERY_LOOP_US = 1000
RCVBUF_B = 4 << 20  # the station's receive buffer (Linux caps it at net.core.rmem_max)
PERIOD_US = 1e6 / 76  # the control period of the default vehicle
DRAIN = 256  # datagrams read before the waiting test is woken
START = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0)  # sitl serve's defaults as reset parameters


def note(key: str, value: Any) -> None:
    """A measured figure (``-s`` shows them)."""
    print(f"[figure] {key} = {value}", file=sys.stderr)


def euler_q(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, ...]:
    return tuple(float(c) for c in quat.from_euler_deg((roll_deg, pitch_deg, yaw_deg)))


def angle_deg(q_a: Any, q_b: Any) -> float:
    """Geodesic angle between two attitudes (deg)."""
    e = quat.multiply(quat.conjugate(tuple(q_a)), tuple(q_b))
    return math.degrees(2.0 * math.asin(min(1.0, math.sqrt(e[1]**2 + e[2]**2 + e[3]**2))))


def tilt_deg(q: Any) -> float:
    """Angle between the body z axis and the vertical (deg)."""
    q0, q1, q2, q3 = q
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (q1 * q1 + q2 * q2)))))


class Row(NamedTuple):
    """One HIL_STATE_QUATERNION: simulated time, height above home (m), climb (m/s up), q."""

    t_us: int
    height_m: float
    climb_m_s: float
    q: tuple[float, float, float, float]


_TIME = operator.attrgetter("t_us")


@dataclass
class Heard:
    """A message as the station heard it: its index, the simulated time of the truth before."""

    i: int
    t_us: int
    msg: Any


class Station:
    """A ground station on the autopilot's GCS port, driven on simulated time.

    A thread reads the link: it keeps every message with the simulated time it was heard
    at, the truth rows and the STATUSTEXTs, and sends (under one lock) a HEARTBEAT every
    second, the sticks (:attr:`sticks`, MANUAL_CONTROL x, y, z, r) every
    :data:`STICK_PERIOD_US` and the setpoint (:attr:`setpoint`, SET_ATTITUDE_TARGET) every
    :data:`SETPOINT_PERIOD_US` of simulated time.
    """

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Room for a second or more of traffic (the truth every loop at ~30x real time), so
        # that a test process held up by a busy machine loses no datagram.
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_B)
        self.sock.bind(("127.0.0.1", port))
        self.codec = make_codec(255, 190)
        self.peer: tuple[str, int] | None = None
        self.t_us = -1
        self.rows: list[Row] = []
        self.heard: list[Heard] = []
        self.texts: list[tuple[int, int, str]] = []
        self.sticks: tuple[int, int, int, int] | None = None
        self.setpoint: tuple[tuple[float, ...], float, int] | None = None
        self._assembler = StatusTextAssembler()
        self._next_stick_us = 0
        self._plan: list[tuple[int, tuple[int, int, int, int] | None]] = []
        self._next_setpoint_us = 0
        self._next_beat = 0.0
        self._send_lock = threading.Lock()
        self._changed = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        self.wait_until(lambda: self.peer is not None, "a HEARTBEAT from the vehicle")

    # ------------------------------------------------------------------ the link
    def _run(self) -> None:
        while not self._stop.is_set():
            if time.monotonic() >= self._next_beat and self.peer is not None:
                self.send(_M.MAVLink_heartbeat_message(_M.MAV_TYPE_GCS,
                                                       _M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
                self._next_beat = time.monotonic() + HEARTBEAT_PERIOD_S
            try:
                self.sock.settimeout(0.02)
                for _ in range(DRAIN):  # what is queued, then one wake-up of the waiters
                    data, addr = self.sock.recvfrom(65536)
                    self._datagram(data, addr)
                    self.sock.settimeout(0.0)
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                return
            with self._changed:
                self._changed.notify_all()

    def _datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        for msg in self.codec.parse_buffer(data) or ():
            if msg.get_srcSystem() != 1:
                continue
            if self.peer is None and msg.get_type() == "HEARTBEAT":
                self.peer = addr
            self._take(msg)

    def _take(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            self.t_us = int(msg.time_usec)
            self.rows.append(Row(self.t_us, (msg.alt - HOME_ALT_MM) / 1000.0, -msg.vz / 100.0,
                                 tuple(float(c) for c in msg.attitude_quaternion)))
            self._stream()
            return
        self.heard.append(Heard(len(self.heard), self.t_us, msg))
        if kind == "STATUSTEXT":
            got = self._assembler.add(msg)
            if got is not None:
                self.texts.append((self.t_us, *got))

    def _stream(self) -> None:
        """Sticks and setpoint, on the simulated time just heard."""
        t = self.t_us
        while self._plan and self._plan[0][0] <= t:  # a planned change is due
            self.sticks = self._plan.pop(0)[1]
            self._next_stick_us = t
        sticks, setpoint = self.sticks, self.setpoint
        if sticks is not None and t >= self._next_stick_us:
            self.send(_M.MAVLink_manual_control_message(1, *sticks, 0))
            self._next_stick_us = t + STICK_PERIOD_US
        if setpoint is not None and t >= self._next_setpoint_us:
            q, thrust, mask = setpoint
            self.send(_M.MAVLink_set_attitude_target_message(
                t // 1000 % 2**32, 1, 1, mask, list(q), 0.0, 0.0, 0.0, thrust))
            self._next_setpoint_us = t + SETPOINT_PERIOD_US

    def plan_sticks(self, *changes: tuple[float, tuple[int, int, int, int] | None]) -> int:
        """Stick changes at ``(seconds from now, sticks)`` of simulated time, made by the
        link's thread as the time is heard (so their spacing does not depend on when this
        thread is scheduled); returns when the last is made, that time (us)."""
        t0 = self.now_us()
        self._plan = [(t0 + round(dt * 1e6), sticks) for dt, sticks in changes]
        end = self._plan[-1][0]
        self.wait_until(lambda: not self._plan and self.t_us >= end, "the planned sticks")
        return self.t_us

    def send(self, msg: Any) -> None:
        assert self.peer is not None
        with self._send_lock:
            self.sock.sendto(msg.pack(self.codec), self.peer)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()

    # ------------------------------------------------------------------ waiting
    def wait_until(self, cond: Callable[[], Any], what: str, timeout_s: float = WAIT_S) -> Any:
        """Block until ``cond()`` is truthy (re-checked as messages come); its value."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                got = cond()
                if got:
                    return got
                left = deadline - time.monotonic()
                assert left > 0, f"no {what} within {timeout_s} s of wall time"
                self._changed.wait(min(left, 0.1))

    def sleep_sim(self, seconds: float) -> int:
        """Wait ``seconds`` of simulated time (as heard); returns the time reached (us)."""
        end = self.now_us() + round(seconds * 1e6)
        self.wait_until(lambda: self.t_us >= end, f"simulated time {end} us")
        return self.t_us

    def now_us(self) -> int:
        """The simulated time last heard (truth streamed: see :meth:`stream_truth`)."""
        return self.wait_until(lambda: self.t_us if self.t_us >= 0 else None, "truth")

    def find(self, kind: str, start: int, pred: Callable[[Any], bool] = lambda m: True,
             timeout_s: float = WAIT_S) -> Heard:
        """The first ``kind`` heard at index ``start`` or later that satisfies ``pred``."""
        def look() -> Heard | None:
            for h in self.heard[start:]:
                if h.msg.get_type() == kind and pred(h.msg):
                    return h
            return None
        return self.wait_until(look, kind, timeout_s)

    def text(self, pattern: str, start: int = 0, timeout_s: float = WAIT_S) -> tuple[int, str]:
        """The first STATUSTEXT from index ``start`` matching ``pattern``: (t_us, text)."""
        regex = re.compile(pattern, re.IGNORECASE)

        def look() -> tuple[int, str] | None:
            for t, _, text in self.texts[start:]:
                if regex.search(text):
                    return t, text
            return None
        try:
            return self.wait_until(look, f"STATUSTEXT /{pattern}/", timeout_s)
        except AssertionError:
            raise AssertionError(f"no STATUSTEXT /{pattern}/; got "
                                 f"{[t for _, _, t in self.texts[start:]]}") from None

    # ------------------------------------------------------------------ requests
    def command(self, command: int, *params: float, timeout_s: float = 5.0) -> Any:
        """COMMAND_LONG to the autopilot; its (first) COMMAND_ACK."""
        return self.command_heard(command, *params, timeout_s=timeout_s).msg

    def command_heard(self, command: int, *params: float, timeout_s: float = 5.0) -> Heard:
        """COMMAND_LONG to the autopilot; its (first) COMMAND_ACK as heard."""
        p = [*(float(x) for x in params), *([0.0] * 7)][:7]
        start = len(self.heard)
        self.send(_M.MAVLink_command_long_message(1, 1, command, 0, *p))
        return self.find("COMMAND_ACK", start, lambda m: m.command == command, timeout_s)

    def set_mode(self, main: int) -> int:
        """SET_MODE (as QGroundControl changes a PX4 mode): the DO_SET_MODE ack's result."""
        start = len(self.heard)
        self.send(_M.MAVLink_set_mode_message(1, _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                              main << 16))
        return int(self.find("COMMAND_ACK", start,
                             lambda m: m.command == _M.MAV_CMD_DO_SET_MODE).msg.result)

    def arm(self) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM 1; the result."""
        return int(self.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result)

    def param(self, name: str) -> float:
        start = len(self.heard)
        self.send(_M.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
        return float(self.find("PARAM_VALUE", start, lambda m: m.param_id == name).msg
                     .param_value)

    def set_param(self, name: str, value: float) -> None:
        start = len(self.heard)
        self.send(_M.MAVLink_param_set_message(1, 1, name.encode(), value,
                                               _M.MAV_PARAM_TYPE_REAL32))
        echo = self.find("PARAM_VALUE", start, lambda m: m.param_id == name).msg
        assert echo.param_value == pytest.approx(value, rel=1e-6), f"{name} not set: {echo}"

    def stream_truth(self) -> None:
        """HIL_STATE_QUATERNION every loop on this link (the ground truth, ours on request)."""
        ack = self.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL,
                           _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, EVERY_LOOP_US)
        assert ack.result == _M.MAV_RESULT_ACCEPTED, ack
        self.now_us()

    def heartbeat(self, start: int | None = None) -> Any:
        """The next HEARTBEAT of the autopilot."""
        return self.find("HEARTBEAT", len(self.heard) if start is None else start,
                         lambda m: m.get_srcComponent() == 1).msg

    def lost_rows(self, t0_us: int, t1_us: int) -> int:
        """Truth rows (one per control period) missing between two times: datagrams lost."""
        rows = self.rows_between(t0_us, t1_us)
        return round((rows[-1].t_us - rows[0].t_us) / PERIOD_US) + 1 - len(rows)

    def rows_between(self, t0_us: int, t1_us: int) -> list[Row]:
        """The truth rows of ``t0_us <= t <= t1_us`` (simulated time only runs forward)."""
        rows = self.rows[:]
        return rows[bisect.bisect_left(rows, t0_us, key=_TIME):
                    bisect.bisect_right(rows, t1_us, key=_TIME)]

    def row_at(self, t_us: int) -> Row:
        """The first truth row at or after ``t_us``."""
        self.wait_until(lambda: self.rows and self.rows[-1].t_us >= t_us, f"truth at {t_us} us")
        rows = self.rows[:]
        return rows[bisect.bisect_left(rows, t_us, key=_TIME)]


def main_mode(heartbeat: Any) -> int:
    return int(heartbeat.custom_mode) >> 16 & 0xFF


def armed(heartbeat: Any) -> bool:
    return bool(heartbeat.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED)


# ----------------------------------------------------------------------------- flights
def take_off_in(station: Station, mode: int) -> int:
    """Mode, then arm; returns the release time (us) the simulator reported."""
    assert station.set_mode(mode) == _M.MAV_RESULT_ACCEPTED, f"mode {mode} refused: " \
        f"{[t for _, _, t in station.texts[-3:]]}"
    start = len(station.texts)
    result = station.arm()
    assert result == _M.MAV_RESULT_ACCEPTED, \
        f"arming refused ({result}): {[t for _, _, t in station.texts[start:]]}"
    _, text = station.text(r"sim: released at t=", start)
    return round(float(re.search(r"t=([-\d.]+)", text).group(1)) * 1e6)


def logged(stack: LiveStack, kind: str, source: int | None = 255) -> list[tuple[int, Any]]:
    """The ``kind`` messages of the autopilot's flight log from system ``source`` (None: any),
    each with the simulated time it was logged at.

    The log's stamps are Unix time: the time the log opened plus the autopilot clock's
    advance, which in lockstep is simulated time; the offset is read off the first
    HIL_STATE_QUATERNION of the simulator (logged at its own ``time_usec``).
    """
    time.sleep(0.25)  # the log is flushed every 0.1 s
    path = stack.log_path()
    first = next(r for r in read_tlog(path, types={"HIL_STATE_QUATERNION"})
                 if r.msg.get_srcComponent() == SIM_COMPONENT_ID)
    offset_us = first.t_us - int(first.msg.time_usec)
    return [(r.t_us - offset_us, r.msg) for r in read_tlog(path, types={kind})
            if source is None or r.msg.get_srcSystem() == source]


def received(stack: LiveStack, kind: str) -> list[tuple[int, Any]]:
    """What the autopilot received of ``kind`` from the station: (simulated time, message)."""
    return logged(stack, kind, 255)


def reset(station: Station, *params: float) -> Any:
    """MAV_CMD_BA_SIM_RESET (NaN: keep); its one final COMMAND_ACK."""
    return reset_heard(station, *params).msg


def reset_heard(station: Station, *params: float) -> Heard:
    """MAV_CMD_BA_SIM_RESET (NaN: keep); its one final COMMAND_ACK as heard."""
    p = [*params, *([math.nan] * 7)][:7]
    return station.command_heard(RESET, *p, timeout_s=WAIT_S)


def first_stick_time(sticks: list[tuple[int, Any]], z: int, after_us: int = -1) -> int:
    """When the autopilot first received a MANUAL_CONTROL with throttle ``z`` after a time."""
    got = [t for t, m in sticks if m.z == z and t > after_us]
    assert got, f"the autopilot received no MANUAL_CONTROL z={z} after {after_us} us"
    return got[0]


def texts_since(station: Station, start: int) -> list[str]:
    return [t for _, _, t in station.texts[start:]]


# ============================================================================ one stack
@pytest.fixture(scope="class")
def one_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveStack, Station]]:
    """A lockstep stack at the default 10 m, noise on, its flight log, and a station."""
    stack = LiveStack(tmp_path_factory.mktemp("issue11_log"), lockstep=True)
    station: Station | None = None
    try:
        station = Station(stack.gcs_port)
        station.stream_truth()
        yield stack, station
    finally:
        if station is not None:
            station.close()
        stack.close()


@pytest.fixture
def vehicle(one_stack: tuple[LiveStack, Station]) -> Iterator[tuple[LiveStack, Station]]:
    """The shared stack as at its start (level, at rest, 10 m): reset after a first use.

    Explicit values, not NaN: NaN keeps the last reset's, which a test may have changed.
    """
    stack, station = one_stack
    station.sticks = station.setpoint = None
    if getattr(station, "used", False):
        ack = reset(station, *START)
        assert ack.result == _M.MAV_RESULT_ACCEPTED, \
            f"reset between tests: result {ack.result}: {texts_since(station, -3)}"
    station.used = True  # type: ignore[attr-defined]
    yield stack, station
    station.sticks = station.setpoint = None


class TestOneStack:
    """Flights on one stack, each from a reset (issue 11 item 6: no restart between flights)."""

    # ------------------------------------------------------------------ 4. reset
    def test_reset_acks_once_then_the_vehicle_is_at_the_new_attitude(
            self, vehicle: tuple[LiveStack, Station]) -> None:
        stack, st = vehicle
        take_off_in(st, STABILIZED)  # flying: the reset must disarm
        st.sleep_sim(1.0)
        assert armed(st.heartbeat())
        t_before = st.t_us
        start, n_texts = len(st.heard), len(st.texts)
        target = euler_q(-28.0, 13.0, -23.0)
        ack_heard = reset_heard(st, -28.0, 13.0, -23.0)
        ack = ack_heard.msg
        assert ack.result == _M.MAV_RESULT_ACCEPTED, \
            f"reset: result {ack.result}: {texts_since(st, n_texts)}"
        att = st.find("ATTITUDE_QUATERNION", ack_heard.i + 1).msg
        err = angle_deg((att.q1, att.q2, att.q3, att.q4), target)
        note("reset.next_attitude_quaternion_error_deg", round(err, 4))
        assert err <= 0.5, f"next ATTITUDE_QUATERNION {err:.3f} deg from the reset attitude"
        after = st.row_at(ack_heard.t_us + 1)
        assert after.t_us > t_before, "simulated time went back at the reset"
        assert angle_deg(after.q, target) <= 0.5
        assert after.height_m == pytest.approx(10.0, abs=0.01)  # NaN: the start's 10 m

        st.sleep_sim(6.0)  # beyond the autopilot's 5 s: still one ACK, no IN_PROGRESS
        acks = [h.msg.result for h in st.heard[start:]
                if h.msg.get_type() == "COMMAND_ACK" and h.msg.command == RESET]
        assert acks == [_M.MAV_RESULT_ACCEPTED], acks
        hb = st.heartbeat()
        assert not armed(hb) and main_mode(hb) == STABILIZED, hb
        held = st.rows[-1]  # held at the new state until armed again
        assert angle_deg(held.q, target) <= 0.5 and held.height_m == pytest.approx(10.0,
                                                                                   abs=0.01)
        st.text(r"^reset", n_texts)
        st.text(r"sim: reset at t=", n_texts)

        # The flight log shows it: the command forwarded to the simulator, and its ACK.
        forwarded = [(t, m) for t, m in logged(stack, "COMMAND_LONG", None) if t >= t_before
                     and m.command == RESET and m.target_component == SIM_COMPONENT_ID]
        assert len(forwarded) == 1 and forwarded[0][1].param1 == pytest.approx(-28.0)
        sim_acks = [(t, m) for t, m in logged(stack, "COMMAND_ACK", None) if t >= t_before
                    and m.command == RESET and m.get_srcComponent() == SIM_COMPONENT_ID]
        assert [m.result for _, m in sim_acks] == [_M.MAV_RESULT_ACCEPTED]
        assert forwarded[0][0] <= sim_acks[0][0] <= ack_heard.t_us

    def test_reset_refusals_are_denied_with_a_reason(
            self, vehicle: tuple[LiveStack, Station]) -> None:
        _, st = vehicle
        # The autopilot refuses what it can see is impossible before it disarms; the
        # simulator refuses a rate beyond its gyro range (which only it knows).
        cases = [((200.0, 0.0, 0.0), r"reset refused: roll 200 deg"),  # |roll| > 180
                 ((0.0, 95.0, 0.0), r"reset refused: pitch 95 deg"),  # |pitch| > 90
                 ((*[math.nan] * 6, -5.0), r"reset refused: height -5 m"),  # below ground
                 ((math.inf, 0.0, 0.0), r"reset refused: param1 is infinite"),
                 ((*[math.nan] * 6, -math.inf), r"reset refused: param7 is infinite"),
                 ((0.0, 0.0, 0.0, 5000.0), r"sim: reset rejected: roll rate 5000")]
        for params, pattern in cases:
            n = len(st.texts)
            ack = reset(st, *params)
            assert ack.result == _M.MAV_RESULT_DENIED, (params, ack)
            _, text = st.text(pattern, n)
            note(f"reset.denied{params}", text)
        # A second reset while one is pending: TEMPORARILY_REJECTED; the first goes through.
        start = len(st.heard)
        for _ in range(2):
            st.send(_M.MAVLink_command_long_message(1, 1, RESET, 0, *[math.nan] * 7))
        st.wait_until(lambda: len([h for h in st.heard[start:]
                                   if h.msg.get_type() == "COMMAND_ACK"
                                   and h.msg.command == RESET]) >= 2, "two reset ACKs")
        results = sorted(h.msg.result for h in st.heard[start:]
                         if h.msg.get_type() == "COMMAND_ACK" and h.msg.command == RESET)
        assert results == sorted([_M.MAV_RESULT_ACCEPTED, _M.MAV_RESULT_TEMPORARILY_REJECTED])

    # ------------------------------------------------------------------ 1. ALTCTL
    def test_altctl_climbs_at_the_stick_rate_then_holds_the_height(
            self, vehicle: tuple[LiveStack, Station]) -> None:
        stack, st = vehicle
        st.set_param("COM_RC_LOSS_T", RC_LOSS_LONG_S)
        v_up = st.param("MPC_Z_VEL_MAX_UP")
        st.sticks = (0, 0, 500, 0)  # centred: PX4 arms ALTCTL with the throttle not above it
        st.sleep_sim(0.2)
        start = len(st.texts)
        t_release = take_off_in(st, ALTCTL)
        st.plan_sticks((2.0, (0, 0, 1000, 0)), (5.0, (0, 0, 500, 0)), (38.0, (0, 0, 500, 0)))

        sticks = received(stack, "MANUAL_CONTROL")
        t_up = first_stick_time(sticks, 1000, t_release)
        t_centre = first_stick_time(sticks, 500, t_up)
        assert 2.5e6 <= t_centre - t_up <= 4.0e6  # 3 s as sent; the link's delay varies
        st.row_at(t_centre + 32_000_000)
        a, b = st.row_at(t_centre - 1_500_000), st.row_at(t_centre)
        climb = (b.height_m - a.height_m) / ((b.t_us - a.t_us) * 1e-6)
        note("altctl.climb", {"m_s": round(climb, 3), "expected_m_s": v_up,
                              "stick_up_s": round((t_centre - t_up) * 1e-6, 3)})
        assert climb == pytest.approx(v_up * 1.0, rel=0.2), \
            f"climb {climb:.2f} m/s at full stick, MPC_Z_VEL_MAX_UP {v_up}"

        hold = st.rows_between(t_centre + 2_000_000, t_centre + 32_000_000)
        assert hold[-1].t_us - hold[0].t_us >= 29_900_000
        h = np.array([r.height_m for r in hold])
        ref = float(h.mean())
        note("altctl.hold", {"mean_m": round(ref, 3), "max_dev_m": round(
            float(np.abs(h - ref).max()), 3), "rms_m": round(float(h.std()), 3),
            "overshoot_m": round(max(r.height_m for r in st.rows_between(
                t_centre, t_centre + 5_000_000)) - b.height_m, 3)})
        assert np.abs(h - ref).max() <= 0.5, f"height left {ref:.2f} +- 0.5 m: " \
            f"{h.min():.2f}..{h.max():.2f}"
        assert not [text for t, _, text in st.texts[start:]
                    if "ground contact" in text and t <= hold[-1].t_us]

        # The barometer noise was on: the pressures the autopilot got minus the ISA pressure
        # of the true height (the default vehicle's noise is 1 Pa, 1-sigma).
        residual_pa = [m.abs_pressure * 100.0 - atmosphere.pressure_pa(
            HOME_ALT_MM / 1000.0 + st.row_at(m.time_usec).height_m)
            for t, m in logged(stack, "HIL_SENSOR", None)
            if t_centre + 2_000_000 <= t <= t_centre + 32_000_000]
        note("altctl.baro_noise_pa", round(float(np.std(residual_pa)), 3))
        assert len(residual_pa) >= 30 and np.std(residual_pa) > 0.3

    # ------------------------------------------------------------------ 2. stick loss
    def test_stick_loss_levels_holds_the_height_and_says_so(
            self, vehicle: tuple[LiveStack, Station]) -> None:
        stack, st = vehicle
        st.set_param("COM_RC_LOSS_T", RC_LOSS_LONG_S)
        tilt_max = st.param("MPC_MAN_TILT_MAX")
        st.sticks = (0, 500, 500, 0)  # half right roll, throttle centred
        st.sleep_sim(0.2)
        t_release = take_off_in(st, ALTCTL)
        st.sleep_sim(3.0)
        rolled = tilt_deg(st.rows[-1].q)
        assert rolled == pytest.approx(0.5 * tilt_max, abs=2.0)
        loss_s = 0.5  # PX4's default COM_RC_LOSS_T
        st.set_param("COM_RC_LOSS_T", loss_s)
        st.sleep_sim(0.3)
        land_speed = st.param("MPC_LAND_SPEED")
        n = len(st.texts)
        st.sticks = None
        st.sleep_sim(10.0)  # long enough for the failsafe descent to start (modes.py)
        n_back = len(st.texts)
        st.sticks = (0, 500, 500, 0)  # the sticks again: regained, the stick's roll again
        st.text(r"regain", n_back)
        st.sleep_sim(3.0)
        assert tilt_deg(st.rows[-1].q) == pytest.approx(rolled, abs=2.0)

        sticks = [t for t, _ in received(stack, "MANUAL_CONTROL") if t >= t_release]
        i = int(np.argmax(np.diff(sticks)))  # the longest gap: the sticks stopped
        t_last = sticks[i]
        assert sticks[i + 1] - t_last >= 9_000_000, "the sticks did not stop for 10 s"
        st.row_at(t_last + 10_000_000)
        lost = [(t, text) for t, _, text in st.texts[n:n_back] if t >= t_last
                and re.search(r"lost|loss", text, re.IGNORECASE)]
        assert lost, f"no stick-loss STATUSTEXT: {texts_since(st, n)}"
        t_loss = lost[0][0]
        note("stick_loss", {"text": lost[0][1], "after_s": round((t_loss - t_last) * 1e-6, 3)})
        assert loss_s - 0.03 <= (t_loss - t_last) * 1e-6 <= loss_s + 0.1
        tilts = [(r.t_us, tilt_deg(r.q)) for r in st.rows_between(t_last, t_last + 6_000_000)]
        worst = max(a for t, a in tilts if t >= t_last + 2_000_000)
        final = max(a for t, a in tilts if t >= t_last + 4_000_000)
        note("stick_loss.tilt_deg", {"from_2s": round(worst, 3), "from_4s": round(final, 3)})
        assert worst <= SETTLE_BAND_DEG, \
            f"not level 2 s after the sticks stopped: tilt {worst:.2f} deg"
        assert final <= 1.0, f"not level 4 s after the sticks stopped: tilt {final:.2f} deg"
        h0 = st.row_at(t_last).height_m
        dev = max(abs(r.height_m - h0) for r in st.rows_between(t_last, t_last + 4_000_000))
        note("stick_loss.height_dev_m", round(dev, 3))
        assert dev <= 0.5, f"height moved {dev:.2f} m after the stick loss"
        # Then the documented descent (PX4's land after the failsafe delay) at MPC_LAND_SPEED.
        a, b = st.row_at(t_last + 8_000_000), st.row_at(t_last + 10_000_000)
        descent = (a.height_m - b.height_m) / ((b.t_us - a.t_us) * 1e-6)
        onset = next(r.t_us for r in st.rows_between(t_loss, b.t_us)
                     if r.height_m < h0 - 0.2)
        note("stick_loss.descent", {"m_s": round(descent, 3), "expected_m_s": land_speed,
                                    "starts_after_loss_s": round((onset - t_loss) * 1e-6, 2)})
        assert descent == pytest.approx(land_speed, rel=0.2)

    # ------------------------------------------------------------------ 6. thrust ignore
    def test_tilted_offboard_with_thrust_ignore_holds_the_height(
            self, vehicle: tuple[LiveStack, Station]) -> None:
        stack, st = vehicle
        st.set_param("COM_OF_LOSS_T", OF_LOSS_LONG_S)
        q_ref = euler_q(15.0, 0.0, 0.0)
        # The new user's setpoint (thrust 0.58) with the thrust-ignore bit: height held.
        st.setpoint = (q_ref, 0.58, IGNORE_RATES | THRUST_IGNORE)
        st.sleep_sim(0.3)
        start = len(st.texts)
        t0 = take_off_in(st, OFFBOARD)
        h0 = st.row_at(t0).height_m
        st.sleep_sim(20.5)
        rows = st.rows_between(t0, t0 + 20_000_000)
        dev = max(abs(r.height_m - h0) for r in rows)
        err = max(angle_deg(r.q, q_ref) for r in rows if r.t_us >= t0 + 5_000_000)
        note("offboard_thrust_ignore", {
            "height_dev_m": round(dev, 3), "attitude_err_deg": round(err, 3),
            "height_range_m": (round(min(r.height_m for r in rows) - h0, 3),
                               round(max(r.height_m for r in rows) - h0, 3))})
        assert rows[-1].t_us - rows[0].t_us >= 19_900_000
        assert dev <= 1.0, f"height moved {dev:.2f} m at roll 15 deg with thrust ignored"
        assert err <= 1.0
        assert not [t for t in texts_since(st, start) if "ground contact" in t]
        assert main_mode(st.heartbeat()) == OFFBOARD

        # Without the bit the thrust is the setpoint's again (PX4's meaning): 0.7 climbs.
        st.setpoint = (q_ref, 0.7, IGNORE_RATES)
        st.sleep_sim(3.5)
        t1 = next(t for t, m in received(stack, "SET_ATTITUDE_TARGET")
                  if t > t0 and not m.type_mask & THRUST_IGNORE)
        climbed = st.row_at(t1 + 3_000_000).height_m - st.row_at(t1).height_m
        note("offboard_thrust_0.7.climb_3s_m", round(climbed, 3))
        assert climbed >= 3.0, f"thrust 0.7 without the bit climbed {climbed:.2f} m in 3 s"


# ============================================================================ 3. test stand
def test_test_stand_holds_roll_30_deg_for_120_s_without_ground() -> None:
    stack = LiveStack(None, lockstep=True, sim_args=["--test-stand"])
    st: Station | None = None
    try:
        st = Station(stack.gcs_port)
        st.stream_truth()
        st.set_param("COM_OF_LOSS_T", OF_LOSS_LONG_S)
        q_ref = euler_q(30.0, 0.0, 0.0)
        st.setpoint = (q_ref, st.param("MPC_THR_HOVER"), IGNORE_RATES)
        st.sleep_sim(0.3)
        start = len(st.texts)
        t0 = take_off_in(st, OFFBOARD)
        h0 = st.row_at(t0).height_m
        st.sleep_sim(120.5)
        rows = st.rows_between(t0, t0 + 120_000_000)
        assert rows[-1].t_us - rows[0].t_us >= 119_900_000
        settled = [r for r in rows if r.t_us >= t0 + 5_000_000]
        err = max(angle_deg(r.q, q_ref) for r in settled)
        moved = max(abs(r.height_m - h0) for r in rows)
        note("test_stand", {"attitude_err_deg": round(err, 3), "height_moved_m": moved})
        assert err <= 1.0, f"attitude {err:.2f} deg from roll 30 deg after settling"
        assert moved == 0.0, "the test stand let the vehicle translate"
        assert not [t for t in texts_since(st, start) if "ground contact" in t]
        assert main_mode(st.heartbeat()) == OFFBOARD and armed(st.heartbeat())
    finally:
        if st is not None:
            st.close()
        stack.close()


# ============================================================================ 5. telemetry
PX4_NORMAL_HZ = {"ALTITUDE": 1.0, "VFR_HUD": 4.0, "EXTENDED_SYS_STATE": 1.0}
"""PX4's MAVLINK_MODE_NORMAL defaults (mavlink_main.cpp, configure_streams_to_default)."""


def test_height_telemetry_streams_by_default_with_the_landed_state(tmp_path: Path) -> None:
    stack = LiveStack(tmp_path, lockstep=True, sim_args=["--altitude-m", "0"])
    st: Station | None = None
    try:
        st = Station(stack.gcs_port)
        st.stream_truth()  # the only interval this station asks for
        start, t_start = len(st.heard), st.now_us()
        t_end = st.sleep_sim(10.0)
        span_s = (t_end - t_start) * 1e-6
        assert st.lost_rows(t_start, t_end) == 0, "the station lost datagrams: no rates"
        got = {k: [h for h in st.heard[start:] if h.msg.get_type() == k and
                   h.msg.get_srcComponent() == 1] for k in PX4_NORMAL_HZ}
        rates = {k: round(len(v) / span_s, 2) for k, v in got.items()}
        note("height_telemetry.default_rates_hz", rates)
        for kind, hz in PX4_NORMAL_HZ.items():
            assert rates[kind] == pytest.approx(hz, rel=0.25), (kind, rates)
        on_ground = got["EXTENDED_SYS_STATE"][-1].msg
        assert on_ground.landed_state == _M.MAV_LANDED_STATE_ON_GROUND, on_ground
        assert on_ground.vtol_state == _M.MAV_VTOL_STATE_UNDEFINED  # a multicopter
        alt = got["ALTITUDE"][-1].msg
        assert abs(alt.altitude_relative) <= 0.5 and abs(alt.altitude_local) <= 0.5, alt
        assert alt.altitude_amsl == pytest.approx(HOME_ALT_MM / 1000.0, abs=0.5), alt
        assert math.isnan(alt.bottom_clearance)  # no range finder
        hud = got["VFR_HUD"][-1].msg
        assert hud.alt == pytest.approx(HOME_ALT_MM / 1000.0, abs=0.5), hud
        assert hud.groundspeed == hud.airspeed == 0.0 and 0 <= hud.heading <= 359, hud

        # Take off in ALTCTL (stick up), then hold: IN_AIR, the height estimate follows.
        st.set_param("COM_RC_LOSS_T", RC_LOSS_LONG_S)
        st.sticks = (0, 0, 500, 0)
        st.sleep_sim(0.2)
        take_off_in(st, ALTCTL)
        climbing = len(st.heard)
        st.sticks = (0, 0, 1000, 0)
        st.wait_until(lambda: st.rows[-1].height_m >= 5.0, "a height of 5 m")
        st.sticks = (0, 0, 500, 0)
        huds = [h.msg for h in st.heard[climbing:] if h.msg.get_type() == "VFR_HUD"]
        assert max(m.climb for m in huds) >= 1.0, [m.climb for m in huds]
        st.sleep_sim(5.0)
        flying = len(st.heard)
        st.sleep_sim(5.0)
        states = [h.msg.landed_state for h in st.heard[flying:]
                  if h.msg.get_type() == "EXTENDED_SYS_STATE"]
        assert states and set(states) == {_M.MAV_LANDED_STATE_IN_AIR}, states
        hover = 100.0 * st.param("MPC_THR_HOVER")
        throttles = [h.msg.throttle for h in st.heard[flying:] if h.msg.get_type() == "VFR_HUD"]
        assert throttles and all(abs(t - hover) <= 10 for t in throttles), (hover, throttles)
        errors = [h.msg.altitude_relative - st.row_at(h.t_us).height_m
                  for h in st.heard[flying:] if h.msg.get_type() == "ALTITUDE"]
        note("height_telemetry.estimate_minus_truth_m", [round(e, 3) for e in errors])
        assert errors and max(abs(e) for e in errors) <= 0.5
    finally:
        if st is not None:
            st.close()
        stack.close()
