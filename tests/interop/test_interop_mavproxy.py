"""Interoperability with MAVProxy 1.8.75, driven through its standard input.

MAVProxy runs as a child process against a real simulator and autopilot (real time):
``python -u -m MAVProxy.mavproxy --master=udpin:127.0.0.1:PORT --no-state --nowait``, its
commands written to its stdin one line at a time and its output read line by line (no
``--daemon``/``--non-interactive``: those stop it reading stdin); closing stdin ends it.
It runs with its default dialect (ardupilotmega, which includes common.xml) and without
``MAVLINK20`` in its environment: it detects MAVLink 2 from the vehicle's frames.

A second ground station on the same GCS link, a plain pymavlink ``mavutil`` client
(``udpout:`` to the autopilot's GCS port, heartbeating as a GCS), streams
SET_ATTITUDE_TARGET when OFFBOARD needs it and checks the HEARTBEAT every ground station
gets.  The autopilot's flight log shows what MAVProxy sent (the MAVLink FTP attempt, its
NAK, then the parameter protocol).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from live_stack import LiveStack

import mavlink_dialect
from airframe.vehicle import load_vehicle
from autopilot.params import ParamStore
from mavlink_dialect import mavlink as M
from mavlink_dialect.tlog import read_tlog
from sitl.processes import free_udp_port

pytestmark = pytest.mark.timeout(80)

PARAM_COUNT = ParamStore.for_airframe(load_vehicle()).count
STABILIZED = 7 << 16
ALTCTL = 2 << 16
OFFBOARD = 6 << 16
HOLD = 4 << 16 | 3 << 24
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED


ACK_PATTERN = re.compile(r"Got COMMAND_ACK: (\w+): (\w+)")
"""An ``answer`` pattern that names a command's ACK and its result."""


class WrongAnswer(AssertionError):
    """MAVProxy printed the command's answer, and it is not the one expected."""


class MavProxy:
    """MAVProxy as a child: commands to its stdin, every output line kept with its time."""

    def __init__(self, port: int, cwd: Path) -> None:
        env = {k: v for k, v in os.environ.items()
               if k not in ("MAVLINK20", "MAVLINK09", "MAVLINK_DIALECT")}
        env.update(HOME=str(cwd), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
             "--no-state", "--nowait"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            bufsize=1, cwd=cwd, env=env)
        self.lines: list[tuple[float, str]] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append((time.monotonic(), line.rstrip("\n")))
                self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return len(self.lines)

    def cmd(self, text: str) -> int:
        """Type a command; returns the mark of the output that follows."""
        mark = self.mark()
        assert self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()
        return mark

    def answer(self, text: str, *patterns: str, tries: int = 3, timeout: float = 5.0) -> int:
        """Type ``text`` until every one of ``patterns`` has been printed since the first try.

        Returns the mark of the first try.  For the answers of an idempotent command: MAVProxy
        hears the vehicle over UDP, and a MAVProxy starved of CPU on a loaded machine can
        have the one COMMAND_ACK or STATUSTEXT of a command dropped by its full receive
        buffer; as a pilot would, the command is typed again (the HEARTBEAT-driven lines,
        "Mode X" and "ARMED", recover by themselves).  Only a *lost* answer is typed again:
        a pattern ``Got COMMAND_ACK: CMD: RESULT`` fails at once when CMD's ACK came with
        another result, and after a retyped success the extra ACKs are awaited, so that a
        late one cannot pass for the next command's.
        """
        acks = [(m.group(1), m.group(2)) for m in map(ACK_PATTERN.fullmatch, patterns) if m]
        first = self.mark()
        for attempt in range(1, tries + 1):
            self.cmd(text)
            try:
                for cmd, want in acks:
                    got = self.expect(rf"Got COMMAND_ACK: {cmd}: (\w+)", timeout, first)
                    if got.group(1) != want:  # an answer, the wrong one: no second try
                        raise WrongAnswer(f"{text!r}: {cmd} {got.group(1)}, not {want}")
                for pattern in patterns:
                    self.expect(pattern, timeout, first)
            except WrongAnswer:
                raise
            except AssertionError:  # not printed in time
                if attempt == tries or self.proc.poll() is not None:
                    raise
                warnings.warn(f"MAVProxy {text!r}: no answer in {timeout} s, typed again "
                              "(a datagram lost by a starved MAVProxy)", stacklevel=2)
                continue
            for cmd, _ in acks:  # one ACK per try: the retried ones come before returning
                deadline = time.monotonic() + timeout
                while (len(re.findall(rf"Got COMMAND_ACK: {cmd}: ", self.output(first)))
                       < attempt and time.monotonic() < deadline):
                    time.sleep(0.05)
            return first
        return first

    def expect(self, pattern: str, timeout: float = 5.0, since: int = 0) -> re.Match[str]:
        """The first output line from ``since`` on matching ``pattern`` (regex search)."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        i = since
        with self._cond:
            while True:
                while i < len(self.lines):
                    match = regex.search(self.lines[i][1])
                    i += 1
                    if match:
                        return match
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    tail = "\n".join(line for _, line in self.lines[-25:])
                    raise AssertionError(f"MAVProxy did not print /{pattern}/ within "
                                         f"{timeout} s; its output ends with:\n{tail}")
                self._cond.wait(min(left, 0.2))

    def output(self, since: int = 0) -> str:
        with self._cond:
            return "\n".join(line for _, line in self.lines[since:])

    def close(self) -> None:
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()  # EOF: MAVProxy stops
            self.proc.wait(10.0)
        except (subprocess.TimeoutExpired, OSError):
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._reader.join(2.0)


class SideGcs:
    """A second ground station (pymavlink mavutil, our dialect) on the same GCS link."""

    def __init__(self, port: int) -> None:
        mavlink_dialect.install_as_pymavlink_dialect()
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}",
                                               dialect=mavlink_dialect.DIALECT_NAME,
                                               source_system=254, source_component=190)
        self.beats: list[tuple[float, int, int]] = []  # t, base_mode, custom_mode
        self.params: list[tuple[float, str, float]] = []
        self.texts: list[tuple[float, str]] = []  # the STATUSTEXT this GCS gets
        self.thrust = 0.5
        self.streaming = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_heartbeat = next_setpoint = 0.0
        mav = self.conn.mav
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_heartbeat:
                mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                   M.MAV_STATE_ACTIVE)
                next_heartbeat = now + 1.0
            if self.streaming.is_set() and now >= next_setpoint:
                mav.set_attitude_target_send(int(now * 1000) % 2**32, 1, 1, 7,
                                             [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.thrust)
                next_setpoint = now + 0.05
            msg = self.conn.recv_match(blocking=True, timeout=0.01)
            while msg is not None:
                kind = msg.get_type()
                with self._lock:
                    if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                        self.beats.append((time.monotonic(), msg.base_mode, msg.custom_mode))
                    elif kind == "PARAM_VALUE":
                        self.params.append((time.monotonic(), msg.param_id, msg.param_value))
                    elif kind == "STATUSTEXT":
                        self.texts.append((time.monotonic(), msg.text))
                msg = self.conn.recv_match(blocking=False)

    def heartbeat(self, custom_mode: int, armed: bool, since: float,
                  timeout: float = 3.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if any(t >= since and c == custom_mode and bool(b & ARMED) == armed
                       for t, b, c in self.beats):
                    return
            time.sleep(0.05)
        with self._lock:
            last = self.beats[-3:]
        raise AssertionError(f"the second GCS saw no HEARTBEAT with custom_mode "
                             f"{custom_mode:#x}, armed={armed} within {timeout} s: {last}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


@dataclass
class Rig:
    stack: LiveStack
    mavproxy: MavProxy
    side: SideGcs
    log_dir: Path
    t_started: float


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    log_dir = tmp_path_factory.mktemp("aplog")
    work = tmp_path_factory.mktemp("mavproxy")
    port = free_udp_port()
    stack = mavproxy = side = None
    try:
        stack = LiveStack(log_dir, gcs_port=port, sim_args=["--altitude-m", "100"])
        t_started = time.monotonic()
        mavproxy = MavProxy(port, work)
        side = SideGcs(stack.gcs_local_port())
        yield Rig(stack, mavproxy, side, log_dir, t_started)
    finally:
        for part in (mavproxy, side, stack):
            if part is not None:
                part.close()


def test_mavproxy_connects_and_downloads_every_parameter(rig: Rig) -> None:
    mp = rig.mavproxy
    mp.expect(r"Detected vehicle 1:1", 10.0)
    mp.expect(rf"Received {PARAM_COUNT} parameters", 10.0)
    assert time.monotonic() - rig.t_started < 8.0, "parameter download too slow"
    # In the autopilot's log: MAVProxy's FTP attempt got a NAK, then PARAM_REQUEST_LIST
    time.sleep(0.3)  # the log is flushed every 0.1 s
    (path,) = sorted(rig.log_dir.glob("*.tlog"))
    ftp_requests, naks, lists = [], [], []
    for rec in read_tlog(path):
        kind = rec.msg.get_type()
        if kind == "FILE_TRANSFER_PROTOCOL" and rec.msg.get_srcSystem() == 255:
            ftp_requests.append(rec)
        elif kind == "FILE_TRANSFER_PROTOCOL" and rec.msg.target_system == 255:
            naks.append(rec)
        elif kind == "PARAM_REQUEST_LIST" and rec.msg.get_srcSystem() == 255:
            lists.append(rec)
    assert ftp_requests, "MAVProxy did not try MAVLink FTP (param_ftp) this time"
    assert naks and all(bytes(r.msg.payload)[3] == 129 for r in naks), "FTP must be NAKed"
    assert len(naks) >= len(ftp_requests)
    assert lists, "MAVProxy never fell back to PARAM_REQUEST_LIST"
    delay_s = (lists[0].t_us - naks[0].t_us) / 1e6
    assert 0 <= delay_s < 2.5, f"PARAM_REQUEST_LIST {delay_s:.2f} s after the NAK"
    # SYS_STATUS (1 Hz) has been heard by now: MAVProxy's fence module reads a missing
    # GEOFENCE health bit as a breach (helper C: "fence breach" on every connection)
    assert "SYS_STATUS" in {r.msg.get_type() for r in read_tlog(path)}
    assert "fence breach" not in mp.output(), mp.output()[-2000:]


def test_param_show_float_and_integers(rig: Rig) -> None:
    mp = rig.mavproxy
    mp.expect(rf"Received {PARAM_COUNT} parameters", 10.0)
    mark = mp.cmd("param show ATT_KAPPA")
    value = mp.expect(r"ATT_KAPPA\s+(\S+)\s*$", 5.0, mark).group(1)
    assert "." in value and abs(float(value) - 0.075) < 1e-6, value
    for name, want in (("SYS_AUTOSTART", "4001"), ("MAV_SYS_ID", "1"), ("ATT_SIGN_SEL", "1")):
        mark = mp.cmd(f"param show {name}")
        shown = mp.expect(rf"{name}\s+(\S+)\s*$", 5.0, mark).group(1)
        assert shown == want, f"{name} shown as {shown!r}: INT32 must be decoded byte-wise"


def test_param_set_and_a_refused_set(rig: Rig) -> None:
    mp, side = rig.mavproxy, rig.side
    mp.expect(rf"Received {PARAM_COUNT} parameters", 10.0)
    t0 = time.monotonic()
    try:
        mark = mp.cmd("param set ATT_KAPPA 0.07")
        time.sleep(0.5)
        mark = mp.cmd("param show ATT_KAPPA")
        assert abs(float(mp.expect(r"ATT_KAPPA\s+(\S+)\s*$", 5.0, mark).group(1)) - 0.07) < 1e-6
        with side._lock:
            seen = [v for t, name, v in side.params if t >= t0 and name == "ATT_KAPPA"]
        assert seen and abs(seen[-1] - 0.07) < 1e-6, "the other GCS did not get the new value"

        mark = mp.cmd("param set ATT_KAPPA 0.2")  # kappa > min(gamma_max)/2 = 0.075
        reason = mp.expect(r"AP: (ATT_KAPPA: .*)$", 5.0, mark).group(1)
        assert "Theorem 1" in reason
        assert "0.075" in reason, f"reason cut short: {reason!r}"
        mp.expect(r"Failed to set ATT_KAPPA to 0.2", 8.0, mark)  # after MAVProxy's retries
        mark = mp.cmd("param show ATT_KAPPA")
        assert abs(float(mp.expect(r"ATT_KAPPA\s+(\S+)\s*$", 5.0, mark).group(1)) - 0.07) < 1e-6
    finally:
        mark = mp.cmd("param set ATT_KAPPA 0.075")
        time.sleep(0.5)
    mark = mp.cmd("param show ATT_KAPPA")
    assert abs(float(mp.expect(r"ATT_KAPPA\s+(\S+)\s*$", 5.0, mark).group(1)) - 0.075) < 1e-6


def test_param_set_of_an_integer_and_a_pymavlink_set_of_the_wrong_type(rig: Rig) -> None:
    """MAVProxy sends an INT32 as INT32 (the type it read); pymavlink's ``param_set_send``
    sends REAL32 unless told: refused, nothing changed, the reason to that GCS only."""
    mp, side = rig.mavproxy, rig.side
    mp.expect(rf"Received {PARAM_COUNT} parameters", 10.0)
    try:
        mp.cmd("param set SYS_FAILURE_EN 1")
        time.sleep(0.5)
        mark = mp.cmd("param show SYS_FAILURE_EN")
        assert mp.expect(r"SYS_FAILURE_EN\s+(\S+)\s*$", 5.0, mark).group(1) == "1"
    finally:
        mp.cmd("param set SYS_FAILURE_EN 0")
        time.sleep(0.5)
    mark = mp.cmd("param show SYS_FAILURE_EN")
    assert mp.expect(r"SYS_FAILURE_EN\s+(\S+)\s*$", 5.0, mark).group(1) == "0"
    assert "SYS_FAILURE_EN is INT32" not in mp.output()

    t0 = time.monotonic()
    side.conn.param_set_send("SIM_TWIST_TIME", 100.0)  # INT32, sent as pymavlink's REAL32
    deadline = time.monotonic() + 5.0
    want = "SIM_TWIST_TIME is INT32, not REAL32: refused"
    while time.monotonic() < deadline:  # the text and the echo, in either order
        with side._lock:
            got = [text for t, text in side.texts if t >= t0 and "SIM_TWIST_TIME" in text]
            echoed = [v for t, name, v in side.params if t >= t0 and name == "SIM_TWIST_TIME"]
        if got and echoed:
            break
        time.sleep(0.05)
    assert got == [want], got
    assert echoed and echoed[-1] == 0.0, "the unchanged value (0) must be echoed"
    mark = mp.cmd("param show SIM_TWIST_TIME")
    assert mp.expect(r"SIM_TWIST_TIME\s+(\S+)\s*$", 5.0, mark).group(1) == "0"


def test_wp_load_is_refused_with_the_reason(rig: Rig, tmp_path: Path) -> None:
    """``wp load``: MISSION_COUNT answered at once by MISSION_ACK UNSUPPORTED and a text."""
    mp = rig.mavproxy
    mp.expect(rf"Received {PARAM_COUNT} parameters", 10.0)
    mission = tmp_path / "mission.txt"
    mission.write_text("QGC WPL 110\n"
                       "0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1\n"
                       "1\t0\t3\t22\t0\t0\t0\t0\t47.397742\t8.545594\t10.0\t1\n"
                       "2\t0\t3\t16\t0\t0\t0\t0\t47.398000\t8.546000\t10.0\t1\n")
    mark = mp.cmd(f"wp load {mission}")
    mp.expect(r"Loaded 3 waypoints", 5.0, mark)
    mp.expect(r"Got MISSION_ACK: TYPE_MISSION: UNSUPPORTED", 5.0, mark)
    reason = mp.expect(r"AP: (mission upload refused: .*)$", 5.0, mark).group(1)
    assert "no missions" in reason and "altitude" in reason, reason
    mark = mp.cmd("wp list")
    mp.expect(r"Requesting 0 waypoints", 5.0, mark)
    assert "Traceback" not in mp.output()


def test_takeoff_and_reboot_say_why_they_are_unsupported(rig: Rig) -> None:
    mp = rig.mavproxy
    mp.expect(rf"Received {PARAM_COUNT} parameters", 10.0)
    mp.answer("takeoff 10", r"AP: takeoff not supported: arm in ALTCTL and raise the throttle",
              r"Got COMMAND_ACK: NAV_TAKEOFF: UNSUPPORTED")
    mp.answer("reboot", r"AP: reboot/shutdown not supported: restart the autopilot process",
              r"Got COMMAND_ACK: PREFLIGHT_REBOOT_SHUTDOWN: UNSUPPORTED")


def test_modes_arming_and_offboard_from_mavproxy(rig: Rig) -> None:
    mp, side = rig.mavproxy, rig.side
    mp.expect(rf"Received {PARAM_COUNT} parameters", 10.0)
    mark = mp.cmd("param show MPC_THR_HOVER")
    side.thrust = float(mp.expect(r"MPC_THR_HOVER\s+(\S+)\s*$", 5.0, mark).group(1))
    try:
        # STABILIZED (main 7), and a mode this vehicle cannot fly (POSCTL, main 3)
        mark = mp.cmd("long DO_SET_MODE 1 7 0")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 5.0, mark)
        mark = mp.cmd("long DO_SET_MODE 1 3 0")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: (DENIED|TEMPORARILY_REJECTED)", 5.0, mark)
        # OFFBOARD without setpoints: refused, retry later
        mark = mp.cmd("long DO_SET_MODE 1 6 0")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: TEMPORARILY_REJECTED", 5.0, mark)

        t = time.monotonic()
        mark = mp.cmd("arm throttle")
        mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 5.0, mark)
        mp.expect(r"ARMED", 5.0, mark)
        side.heartbeat(STABILIZED, True, t)

        side.streaming.set()  # the second GCS streams SET_ATTITUDE_TARGET
        time.sleep(0.5)
        t = time.monotonic()
        mark = mp.cmd("long DO_SET_MODE 1 6 0")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 5.0, mark)
        mp.expect(r"Mode OFFBOARD|OFFBOARD>", 5.0, mark)
        side.heartbeat(OFFBOARD, True, t)

        t = time.monotonic()
        mark = mp.cmd("long DO_SET_MODE 1 4 3")  # AUTO.LOITER: PX4's Hold
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 5.0, mark)
        side.heartbeat(HOLD, True, t)

        mark = mp.cmd("long DO_SET_MODE 1 6 0")
        mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 5.0, mark)
        side.heartbeat(OFFBOARD, True, time.monotonic() - 0.1, 3.0)
        t = time.monotonic()
        side.streaming.clear()  # setpoints stop: STABILIZED after COM_OF_LOSS_T
        mark = mp.mark()
        text = mp.expect(r"AP: (.*offboard.*)$", 3.0, mark).group(1)
        assert "STABILIZED" in text, text
        mp.expect(r"Mode STABILIZED|STABILIZED>", 3.0, mark)
        side.heartbeat(STABILIZED, True, t)
    finally:
        side.streaming.clear()
        t = time.monotonic()
        mark = mp.cmd("disarm")
    mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 5.0, mark)
    side.heartbeat(STABILIZED, False, t)
    assert "Traceback" not in mp.output()


def mavproxy_set_modes(rig: Rig) -> int:
    """How many DO_SET_MODE from MAVProxy (system 255) the autopilot's flight log holds."""
    return sum(1 for rec in rig.stack.log()
               if rec.msg.get_type() == "COMMAND_LONG" and rec.msg.get_srcSystem() == 255
               and rec.msg.command == M.MAV_CMD_DO_SET_MODE)


def test_mavproxy_mode_command(rig: Rig) -> None:
    """MAVProxy's own ``mode``, as a PX4 pilot types it, and what the other GCS sees.

    ``mode`` lists pymavlink's ``px4_map`` (the same for every PX4 vehicle: MAVProxy does not
    read AVAILABLE_MODES).  MAVProxy 1.8.75's ``mode NAME`` sends nothing to a PX4 vehicle,
    ours or PX4's: ``cmd_mode`` passes PX4's ``(base, main, sub)`` tuple to ``set_mode`` as
    one number and packing it fails ("required argument is not a float"); a later MAVProxy
    that sends it must get the answer of the DO_SET_MODE form.  ``mode N`` sends DO_SET_MODE
    with N as the base mode and main mode 0: 208 (MAV_MODE_STABILIZE_ARMED) is STABILIZED,
    92 (MAV_MODE_AUTO_DISARMED) AUTO.MISSION, as PX4's commander reads them; 7 names no mode.
    The modes themselves by ``long DO_SET_MODE 1 MAIN SUB``; MAVProxy shows AUTO.LOITER as
    LOITER.
    """
    mp, side = rig.mavproxy, rig.side
    mp.expect(rf"Received {PARAM_COUNT} parameters", 10.0)
    mark = mp.cmd("mode")
    listed = mp.expect(r"Available modes:\s+(.*)$", 5.0, mark).group(1)
    names = {name.strip() for name in listed.split(",")}
    assert {"STABILIZED", "ALTCTL", "OFFBOARD", "LOITER"} <= names, listed
    t = time.monotonic()
    try:
        # MAVProxy 1.8.75 fails before sending anything; a MAVProxy that sends the command
        # must get the answer of its DO_SET_MODE form (OFFBOARD: no setpoints yet)
        answers = {"ALTCTL": "ACCEPTED", "OFFBOARD": "TEMPORARILY_REJECTED",
                   "LOITER": "ACCEPTED", "POSCTL": "DENIED", "STABILIZED": "ACCEPTED"}
        for name, result in answers.items():
            sent = mavproxy_set_modes(rig)
            mark = mp.cmd(f"mode {name}")
            line = mp.expect(rf"ERROR in command \['{name}'\]|Got COMMAND_ACK: DO_SET_MODE: ",
                             5.0, mark).group(0)
            if line.startswith("ERROR"):  # nothing sent
                assert mavproxy_set_modes(rig) == sent, name
            else:
                mp.expect(rf"Got COMMAND_ACK: DO_SET_MODE: {result}", 5.0, mark)
        mp.answer("long DO_SET_MODE 1 7 0", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED")
        side.heartbeat(STABILIZED, False, time.monotonic())

        t = time.monotonic()
        mark = mp.answer("long DO_SET_MODE 1 2 0",  # ALTCTL, the form that reaches PX4
                         r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED")
        mp.expect(r"Mode ALTCTL|ALTCTL>", 5.0, mark)
        side.heartbeat(ALTCTL, False, t)

        t = time.monotonic()
        mark = mp.answer("mode 208", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED")
        mp.expect(r"Mode STABILIZED|STABILIZED>", 5.0, mark)
        side.heartbeat(STABILIZED, False, t)

        for typed, why in (("mode 7", r"no PX4 main mode in param2"),
                           ("mode 92", r"ENABLED: AUTO\.MISSION is not supported"),
                           ("long DO_SET_MODE 1 3 0", r"POSCTL is not supported"),
                           ("long DO_SET_MODE 1 4 4", r"AUTO\.MISSION is not supported")):
            mp.answer(typed, rf"AP: mode change denied: .*{why}",
                      r"Got COMMAND_ACK: DO_SET_MODE: DENIED")
        mp.answer("long DO_SET_MODE 1 6 0",  # no setpoint stream: retry later
                  r"AP: mode change denied: OFFBOARD needs SET_ATTITUDE_TARGET",
                  r"Got COMMAND_ACK: DO_SET_MODE: TEMPORARILY_REJECTED")

        t = time.monotonic()
        mark = mp.answer("long DO_SET_MODE 1 4 3",  # AUTO.LOITER, PX4's Hold
                         r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED")
        mp.expect(r"Mode LOITER|LOITER>", 5.0, mark)
        side.heartbeat(HOLD, False, t)
    finally:
        t = time.monotonic()
        mp.cmd("long DO_SET_MODE 1 7 0")
    side.heartbeat(STABILIZED, False, t)
    assert "Traceback" not in mp.output()


def test_mavproxy_ftp_lists_and_fetches_the_component_metadata(rig: Rig,
                                                               tmp_path: Path) -> None:
    mp = rig.mavproxy
    mp.expect(rf"Received {PARAM_COUNT} parameters", 10.0)
    mark = mp.cmd("ftp list /")
    general = mp.expect(r"^\s*general\.json\t(\d+)$", 10.0, mark)
    params = mp.expect(r"^\s*parameters\.json\t(\d+)$", 10.0, mark)
    mp.expect(r"Total size", 10.0, mark)
    target = tmp_path / "parameters.json"
    mark = mp.cmd(f"ftp get /parameters.json {target}")
    mp.expect(r"Wrote \d+ bytes to", 15.0, mark)
    deadline = time.monotonic() + 5.0  # MAVProxy prints before it closes the file
    while target.stat().st_size < int(params.group(1)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert target.stat().st_size == int(params.group(1))
    entries = {p["name"]: p for p in json.loads(target.read_text())["parameters"]}
    assert len(entries) == PARAM_COUNT
    assert {"shortDesc", "units", "min", "max"} <= set(entries["ATT_KAPPA"])
    assert int(general.group(1)) > 0
    assert "Traceback" not in mp.output()


class _FakeMavProxy:
    """A MAVProxy stand-in for :meth:`MavProxy.answer`: each typed line gets the next reply
    (None: a lost one) printed 50 ms later."""

    def __init__(self, replies: list[str | None]) -> None:
        self.replies, self.typed = replies, 0
        self.stdin = self

    def write(self, text: str) -> None:
        reply = self.replies[self.typed]
        self.typed += 1
        if reply is not None:
            threading.Timer(0.05, self.print_line, (reply,)).start()

    def print_line(self, line: str) -> None:
        with self.mp._cond:
            self.mp.lines.append((time.monotonic(), line))
            self.mp._cond.notify_all()

    def flush(self) -> None:
        pass

    def poll(self) -> None:
        return None

    def attach(self) -> MavProxy:
        self.mp = MavProxy.__new__(MavProxy)
        self.mp.lines, self.mp._cond, self.mp.proc = [], threading.Condition(), self
        return self.mp


def test_answer_types_again_only_an_answer_that_was_lost() -> None:
    ack = "Got COMMAND_ACK: COMPONENT_ARM_DISARM: {}"
    lost = _FakeMavProxy([None, ack.format("ACCEPTED")])
    with pytest.warns(UserWarning, match="typed again"):
        lost.attach().answer("arm throttle", ack.format("ACCEPTED"), timeout=0.5)
    assert lost.typed == 2
    wrong = _FakeMavProxy([ack.format("TEMPORARILY_REJECTED"), ack.format("ACCEPTED")])
    with pytest.raises(WrongAnswer, match="TEMPORARILY_REJECTED, not ACCEPTED"):
        wrong.attach().answer("arm throttle", ack.format("ACCEPTED"), timeout=0.5)
    assert wrong.typed == 1
