"""Manual control from the three ground stations, against a real stack in lockstep.

- QGroundControl: its virtual joystick's traffic replayed with pymavlink (system 255,
  component 190, as QGroundControl): a GCS HEARTBEAT at 1 Hz and MANUAL_CONTROL at
  25 Hz (QGroundControl's joystick rate, ``_axisFrequencyHz`` = 25; ``x`` pitch, ``y``
  roll, ``r`` yaw in -1000..1000, ``z`` throttle 0..1000 with its centred throttle stick
  at 500).  In STABILIZED: arming refused at mid throttle (PX4's rule), accepted with the
  throttle low; ``y`` = +500 rolls by 0.5 x MPC_MAN_TILT_MAX; ``r`` = +500 turns the
  heading at 0.5 x MPC_MAN_Y_MAX; full yaw stick turns it steadily at the law's limit
  (:data:`autopilot.manual.YAW_RATE_MARGIN` x ATT_RHO_Z, below PX4's MPC_MAN_Y_MAX);
  RC_CHANNELS echoes the sticks.
- MAVProxy, unmodified, driven by its own commands: ``rc 3 1000``, ``arm throttle``,
  ``rc 3 1500``, ``rc 1 1750``, ``rc 1 1250``: the vehicle rolls as channel 1 says.  PX4
  modes by ``long DO_SET_MODE 1 <main mode> 0``, the form that works: MAVProxy 1.8.75's
  ``mode STABILIZED`` answers "ERROR in command ['STABILIZED']: required argument is not
  a float" against a PX4 vehicle (it hands PX4's mode tuple to ``set_mode`` whole).
- MAVSDK's ManualControl plugin: ``set_manual_control_input`` streaming, then
  ``start_altitude_control()`` (ALTCTL), arm, 60 s with ``x`` = +0.3 (a steady forward
  tilt) and ``z`` centred: the height (ground truth, HIL_STATE_QUATERNION on request) stays
  within 1 m of the start, and the simulator never reports ground contact.

The attitude tests fly on the test stand (``sitl serve --test-stand``: the translation is
locked, the airframe turns freely); the altitude test flies free, 60 m up.  The stacks run
in lockstep, so a loaded machine slows the flight down but does not change it; the ground
stations stay on the wall clock (:data:`RC_LOSS_S`).  Everything is judged on simulated
time (``time_boot_ms``, ``time_usec``), from the moment the RC_CHANNELS echo shows that the
new sticks are in use.  What each test measured is printed (``pytest -s``) as
``measured: ...``.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_stack import LiveStack
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from test_interop_mavproxy import MavProxy

import mavlink_dialect
from autopilot.law import Gains
from autopilot.manual import YAW_RATE_MARGIN
from mavlink_dialect import mavlink as M
from mavlink_dialect.constants import HOME_ALT_MM

TILT_MAX_DEG = 35.0  # MPC_MAN_TILT_MAX default
YAW_MAX_DEG_S = 150.0  # MPC_MAN_Y_MAX default
QGC_HZ = 25.0
RC_LOSS_S = 35.0
"""COM_RC_LOSS_T for these tests (PX4's default 0.5 s; 35 s is PX4's maximum): the stacks
run in lockstep, as fast as the autopilot answers, and the ground stations are outside it,
on the wall clock: QGroundControl's 25 Hz, MAVProxy's 10 Hz and MAVSDK's 20 Hz arrive about
every second or three of simulated time (``gcs fly`` raises COM_OF_LOSS_T likewise)."""
HOLD_S = 60.0
SETTLE_S = 3.0
"""Measured after this: the law's step response to a 17.5 deg roll overshoots by about
3 deg and is within 1 deg after about 2.8 s (paper gains, test stand)."""
STABILIZED = 7 << 16
ALTCTL = 2 << 16
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED


class Gcs:
    """A pymavlink ground station on the GCS link: everything received, kept and timed.

    Times: ``t`` the wall clock of arrival; :meth:`sim_s` the autopilot's time
    (``time_boot_ms``: the simulated time in lockstep) of the last message that carries it.
    With ``joystick`` it also sends MANUAL_CONTROL with :attr:`axes` at :data:`QGC_HZ`, and
    at once when :meth:`set_axes` changes them (as QGroundControl sends a change).
    """

    def __init__(self, address: str, *, joystick: bool = False) -> None:
        mavlink_dialect.install_as_pymavlink_dialect()
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(address,
                                               dialect=mavlink_dialect.DIALECT_NAME,
                                               source_system=255, source_component=190)
        self.joystick = joystick
        self.axes = (0, 0, 500, 0)  # x, y, z, r
        self.received: list[tuple[float, Any]] = []
        self._boot_ms = 0
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._changed = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_beat = next_stick = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_beat:  # (udpin: sent once the vehicle has been heard)
                self.send(lambda mav: mav.heartbeat_send(  # QGroundControl's GCS heartbeat
                    M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, M.MAV_MODE_MANUAL_ARMED, 0,
                    M.MAV_STATE_ACTIVE))
                next_beat = now + 1.0
            if self.joystick and (now >= next_stick or self._changed.is_set()):
                self._changed.clear()
                axes = self.axes
                self.send(lambda mav, a=axes: mav.manual_control_send(1, *a, 0))
                next_stick = now + 1.0 / QGC_HZ
            msg = self.conn.recv_match(blocking=True, timeout=0.005)
            while msg is not None:
                if msg.get_type() != "BAD_DATA":
                    with self._lock:
                        self.received.append((time.monotonic(), msg))
                        if msg.get_srcComponent() == 1 and hasattr(msg, "time_boot_ms"):
                            self._boot_ms = max(self._boot_ms, msg.time_boot_ms)
                msg = self.conn.recv_match(blocking=False)

    def send(self, fn: Callable[[Any], None]) -> None:
        with self._send_lock:
            fn(self.conn.mav)

    def set_axes(self, x: int, y: int, z: int, r: int) -> None:
        """New stick positions (MANUAL_CONTROL units), sent now and then at QGC_HZ."""
        self.axes = (x, y, z, r)
        self._changed.set()

    def sim_s(self) -> float:
        """The autopilot's time (s) of the last message from it that carries one."""
        with self._lock:
            return self._boot_ms / 1000.0

    def wait_sim(self, until_s: float, timeout_s: float = 60.0) -> None:
        """Wait until the autopilot's time reaches ``until_s``."""
        deadline = time.monotonic() + timeout_s
        while self.sim_s() < until_s:
            assert time.monotonic() < deadline, f"autopilot time {self.sim_s()} < {until_s}"
            time.sleep(0.01)

    def since(self, t0: float, kind: str) -> list[tuple[float, Any]]:
        with self._lock:
            return [(t, m) for t, m in self.received if t >= t0 and m.get_type() == kind]

    def wait(self, t0: float, kind: str, check: Callable[[Any], bool] = lambda m: True,
             timeout_s: float = 10.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for _, m in self.since(t0, kind):
                if check(m):
                    return m
            time.sleep(0.01)
        last = [m for _, m in self.since(t0, kind)][-3:]
        raise AssertionError(f"no matching {kind} within {timeout_s} s; last: {last}")

    def sticks_in_use(self, chan: dict[int, int], timeout_s: float = 10.0) -> float:
        """The autopilot's time (s) of the first RC_CHANNELS echo, from now, showing the
        pulses ``chan`` (channel number -> us): when the new sticks took effect."""
        t0 = time.monotonic()
        msg = self.wait(t0, "RC_CHANNELS", lambda m: all(
            getattr(m, f"chan{c}_raw") == v for c, v in chan.items()), timeout_s)
        return msg.time_boot_ms / 1000.0

    def command(self, cmd: int, *p: float) -> Any:
        """COMMAND_LONG to the vehicle; returns its COMMAND_ACK."""
        t0 = time.monotonic()
        params = (*p, *([0.0] * (7 - len(p))))
        self.send(lambda mav: mav.command_long_send(1, 1, cmd, 0, *params))
        return self.wait(t0, "COMMAND_ACK", lambda m: m.command == cmd)

    def param_set(self, name: str, value: float) -> None:
        """PARAM_SET (REAL32) and wait for its PARAM_VALUE echo.

        Sent again after 2 s of silence (a set is idempotent), as a ground station does: on
        a busy machine one UDP datagram can be lost (CI saw no echo at all once).
        """
        t0 = time.monotonic()

        def echoed(m: Any) -> bool:
            return m.param_id == name and abs(m.param_value - value) <= 1e-6 * max(1.0,
                                                                                     abs(value))

        for attempt in range(5):
            self.send(lambda mav: mav.param_set_send(1, 1, name.encode(), value,
                                                     M.MAV_PARAM_TYPE_REAL32))
            try:
                self.wait(t0, "PARAM_VALUE", echoed, 2.0)
                return
            except AssertionError:
                if attempt == 4:
                    raise

    def relax_stick_loss(self) -> None:
        """COM_RC_LOSS_T to :data:`RC_LOSS_S` (see there)."""
        self.param_set("COM_RC_LOSS_T", RC_LOSS_S)

    def texts(self, t0: float) -> list[str]:
        return [m.text for _, m in self.since(t0, "STATUSTEXT")]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


def attitude_deg(gcs: Gcs, t0_s: float, t1_s: float) -> tuple[np.ndarray, np.ndarray]:
    """ATTITUDE of autopilot times in [t0_s, t1_s]: times (s), (roll, pitch, yaw) in deg."""
    rows = sorted({m.time_boot_ms: (m.time_boot_ms / 1000.0, m.roll, m.pitch, m.yaw)
                   for _, m in gcs.since(0.0, "ATTITUDE")
                   if t0_s <= m.time_boot_ms / 1000.0 <= t1_s}.values())
    assert len(rows) > 10, f"only {len(rows)} ATTITUDE in {t1_s - t0_s:.1f} s"
    a = np.array(rows)
    return a[:, 0], np.degrees(a[:, 1:])


def hold(gcs: Gcs, t_effect_s: float, settle_s: float, measure_s: float
         ) -> tuple[np.ndarray, np.ndarray]:
    """The attitude from ``settle_s`` to ``settle_s + measure_s`` after ``t_effect_s``."""
    gcs.wait_sim(t_effect_s + settle_s + measure_s + 0.2)
    return attitude_deg(gcs, t_effect_s + settle_s, t_effect_s + settle_s + measure_s)


def yaw_rate_deg_s(t: np.ndarray, yaw_deg: np.ndarray) -> float:
    """The slope of the unwrapped heading (least squares)."""
    unwrapped = np.degrees(np.unwrap(np.radians(yaw_deg)))
    return float(np.polyfit(t, unwrapped, 1)[0])


@pytest.fixture
def stand(tmp_path: Path) -> Iterator[LiveStack]:
    stack = LiveStack(tmp_path, lockstep=True, sim_args=["--test-stand"])
    try:
        yield stack
    finally:
        stack.close()


def flying_stand_joystick(stand: LiveStack) -> Gcs:
    """A QGroundControl-like joystick on ``stand``, armed with the throttle low."""
    gcs = Gcs(f"udpin:127.0.0.1:{stand.gcs_port}", joystick=True)
    gcs.wait(time.monotonic(), "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
    gcs.relax_stick_loss()
    gcs.set_axes(0, 0, 0, 0)
    gcs.sticks_in_use({3: 1000})
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == M.MAV_RESULT_ACCEPTED
    return gcs


@pytest.mark.timeout(90)
def test_qgroundcontrol_virtual_joystick_rolls_and_turns(stand: LiveStack) -> None:
    gcs = Gcs(f"udpin:127.0.0.1:{stand.gcs_port}", joystick=True)
    try:
        gcs.wait(time.monotonic(), "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        gcs.relax_stick_loss()
        gcs.sticks_in_use({1: 1500, 2: 1500, 3: 1500, 4: 1500})  # mid throttle
        t = time.monotonic()
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
        gcs.wait(t, "STATUSTEXT", lambda m: m.text == "Arming denied: high throttle")

        gcs.set_axes(0, 0, 0, 0)  # throttle down, arm, then back to centre
        gcs.sticks_in_use({3: 1000})
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == M.MAV_RESULT_ACCEPTED
        gcs.set_axes(0, 500, 500, 0)
        t_roll = gcs.sticks_in_use({1: 1750, 3: 1500})
        t, att = hold(gcs, t_roll, SETTLE_S, 2.0)
        _, step = attitude_deg(gcs, t_roll, t_roll + SETTLE_S)
        roll_want = 0.5 * TILT_MAX_DEG
        roll_err = np.abs(att[:, 0] - roll_want)
        print(f"measured: QGC y=+500: roll {att[:, 0].mean():.2f} deg (want {roll_want}), "
              f"max error {roll_err.max():.2f} deg after {SETTLE_S} s (peak "
              f"{step[:, 0].max():.2f} deg before), pitch max {np.abs(att[:, 1]).max():.2f}")
        assert roll_err.max() <= 2.0, att[:, 0]
        assert np.abs(att[:, 1]).max() <= 2.0

        gcs.set_axes(0, 0, 500, 500)
        t_yaw = gcs.sticks_in_use({1: 1500, 4: 1750})
        t, att = hold(gcs, t_yaw, SETTLE_S, 6.0)
        rate = yaw_rate_deg_s(t, att[:, 2])
        rate_want = 0.5 * YAW_MAX_DEG_S
        print(f"measured: QGC r=+500: heading rate {rate:.1f} deg/s (want {rate_want}), "
              f"roll max {np.abs(att[:, 0]).max():.2f} deg")
        assert abs(rate - rate_want) <= 0.1 * rate_want
        assert np.abs(att[:, 0]).max() <= 3.0 and np.abs(att[:, 1]).max() <= 3.0

        gcs.set_axes(0, 0, 0, 0)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0).result == M.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()


@pytest.mark.timeout(60)
def test_qgroundcontrol_full_yaw_stick_turns_steadily(stand: LiveStack) -> None:
    """Full stick: PX4's 150 deg/s is beyond the law's slew limit rho_3 (Corollary 1); the
    stick's rate is limited to YAW_RATE_MARGIN x rho_3 and the heading turns steadily at it
    (a setpoint outrunning the law turns the vehicle back and forth)."""
    gcs = flying_stand_joystick(stand)
    try:
        gcs.set_axes(0, 0, 500, 1000)
        t_full = gcs.sticks_in_use({3: 1500, 4: 2000})
        t, att = hold(gcs, t_full, SETTLE_S, 6.0)
        rate = yaw_rate_deg_s(t, att[:, 2])
        steps = np.diff(np.degrees(np.unwrap(np.radians(att[:, 2]))))
        full_want = min(YAW_MAX_DEG_S, YAW_RATE_MARGIN * math.degrees(Gains.paper().rho_rad_s[2]))
        print(f"measured: QGC r=+1000: heading rate {rate:.1f} deg/s (want {full_want:.1f}), "
              f"{int(np.sum(steps < 0))} of {len(steps)} samples turning back")
        assert abs(rate - full_want) <= 0.1 * full_want
        assert np.all(steps > 0), "the heading turned back"
    finally:
        gcs.close()


@pytest.mark.timeout(90)
def test_mavproxy_rc_override_rolls_the_vehicle(stand: LiveStack, tmp_path: Path) -> None:
    work = tmp_path / "mavproxy"
    work.mkdir()
    mp = MavProxy(stand.gcs_port, work)
    side = Gcs(f"udpout:127.0.0.1:{stand.gcs_local_port()}")  # a second GCS, to read
    try:
        mp.expect(r"Detected vehicle 1:1", 10.0)
        side.relax_stick_loss()
        # mp.answer types a command again if its one answer was lost: MAVProxy's UDP receive
        # buffer (212992 bytes) fills up when a loaded machine starves it of CPU
        mp.answer("long DO_SET_MODE 1 7 0", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED")
        mp.cmd("rc 3 1500")
        side.sticks_in_use({3: 1500})
        mp.answer("arm throttle", r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: TEMPORARILY_REJECTED",
                  r"Arming denied: high throttle")
        mp.cmd("rc 3 1000")
        side.sticks_in_use({3: 1000})
        mp.answer("arm throttle", r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED")
        mp.cmd("rc 3 1500")
        mp.cmd("rc 1 1750")
        t_roll = side.sticks_in_use({1: 1750, 3: 1500})
        t, att = hold(side, t_roll, SETTLE_S, 2.0)
        roll_want = 0.5 * TILT_MAX_DEG  # (1750 - 1500) / 500 of the tilt max
        err = np.abs(att[:, 0] - roll_want)
        print(f"measured: MAVProxy rc 1 1750: roll {att[:, 0].mean():.2f} deg "
              f"(want {roll_want}), max error {err.max():.2f} deg")
        assert err.max() <= 2.0, att[:, 0]
        mp.cmd("rc 1 1250")  # a 35 deg step: twice the settling time
        t_back = side.sticks_in_use({1: 1250})
        t, att = hold(side, t_back, 2 * SETTLE_S, 2.0)
        err = np.abs(att[:, 0] + roll_want)
        print(f"measured: MAVProxy rc 1 1250: roll {att[:, 0].mean():.2f} deg "
              f"(want {-roll_want}), max error {err.max():.2f} deg")
        assert err.max() <= 2.0, att[:, 0]
        mp.cmd("rc 3 1000")
        mp.answer("disarm", r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED")
        assert "Traceback" not in mp.output()
    finally:
        side.close()
        mp.close()


@pytest.fixture
def free_flight(tmp_path: Path) -> Iterator[LiveStack]:
    stack = LiveStack(tmp_path, lockstep=True, sim_args=["--altitude-m", "60"])
    try:
        yield stack
    finally:
        stack.close()


def height_m(truth: Any) -> float:
    return (truth.alt - HOME_ALT_MM) / 1000.0


# MAVSDK's C++ library in a child pytest (tests/own_process.py): a crash in it (one SIGABRT
# in mavsdk_destroy killed a whole CI run) fails this test with its output, not the suite.
@pytest.mark.timeout(120)
@pytest.mark.own_process
async def test_mavsdk_manual_control_altitude_hold_with_forward_tilt(
        free_flight: LiveStack) -> None:
    gcs = Gcs(f"udpin:127.0.0.1:{free_flight.gcs_port}")
    try:
        await asyncio.to_thread(gcs.wait, time.monotonic(), "HEARTBEAT",
                                lambda m: m.get_srcComponent() == 1)
        ack = await asyncio.to_thread(gcs.command, M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                      M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 50_000)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        await asyncio.to_thread(gcs.relax_stick_loss)
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as sdk:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{free_flight.stack.api_port}")
            system = await sdk.first_autopilot(timeout_s=10.0)
            assert system is not None
            manual, action = ManualControlAsync(system), ActionAsync(system)
            telemetry = TelemetryAsync(system)
            sticks = [0.0, 0.0, 0.5, 0.0]
            stop = asyncio.Event()

            async def stream() -> None:
                while not stop.is_set():
                    await manual.set_manual_control_input(*sticks)
                    await asyncio.sleep(0.05)  # 20 Hz, above MAVSDK's 10 Hz minimum

            streamer = asyncio.create_task(stream())
            try:
                await asyncio.to_thread(gcs.sticks_in_use, {3: 1500})
                await manual.start_altitude_control()
                deadline = time.monotonic() + 10.0
                while await telemetry.flight_mode() != FlightMode.ALTCTL:
                    assert time.monotonic() < deadline, "not in ALTCTL"
                    await asyncio.sleep(0.05)
                await action.arm()  # throttle centred: PX4 allows it in ALTCTL
                t_armed = time.monotonic()
                await asyncio.to_thread(gcs.wait_sim, gcs.sim_s() + 3.0)
                sticks[0] = 0.3
                t_start = await asyncio.to_thread(gcs.sticks_in_use, {2: 1650, 3: 1500})
                await asyncio.to_thread(gcs.wait_sim, t_start + HOLD_S + 0.2)
                sticks[0] = 0.0
                truths = sorted({m.time_usec: m for _, m in gcs.since(t_armed,
                                                                       "HIL_STATE_QUATERNION")
                                 }.items())
                start = [m for t, m in truths if t / 1e6 <= t_start][-1]
                window = [m for t, m in truths if t_start <= t / 1e6 <= t_start + HOLD_S]
                heights = np.array([height_m(m) for m in window])
                _, att = attitude_deg(gcs, t_start + SETTLE_S, t_start + HOLD_S)
                texts = gcs.texts(t_armed)
                modes = {m.custom_mode for _, m in gcs.since(t_armed, "HEARTBEAT")
                         if m.get_srcComponent() == 1 and m.base_mode & ARMED}
            finally:
                stop.set()
                await streamer
            with contextlib.suppress(Exception):
                await action.disarm()
        h_start = height_m(start)
        dev = np.abs(heights - h_start)
        print(f"measured: MAVSDK x=+0.3 ALTCTL {HOLD_S:g} s: pitch {att[:, 1].mean():.2f} deg "
              f"(want {-0.3 * TILT_MAX_DEG}), height start {h_start:.2f} m, max deviation "
              f"{dev.max():.2f} m, RMS {math.sqrt(float(np.mean(dev ** 2))):.2f} m, "
              f"{len(heights)} samples")
        assert len(heights) > 0.8 * HOLD_S * 20
        assert dev.max() <= 1.0
        assert abs(att[:, 1].mean() + 0.3 * TILT_MAX_DEG) <= 2.0
        assert not [t for t in texts if "ground" in t.lower()], texts
        assert modes == {ALTCTL}, modes
    finally:
        gcs.close()
