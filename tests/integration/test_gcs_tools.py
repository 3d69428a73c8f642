"""Tests of the ground-station subcommands against a real stack (and a few pure parts).

One real-time simulator + autopilot (sitl.stack.Stack) serves the whole module; it runs on
an event loop in a background thread so that the children's output is drained while the
tests run ``python -m gcs ...`` subprocesses with ``--connect`` to the port the
autopilot sends to.  The autopilot's own flight log (``--log-dir``) is read back to check
what the vehicle received and did.
"""

from __future__ import annotations

import math
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_stack import LiveStack
from rich.console import Console

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from autopilot.params import ParamStore
from gcs.cli import main
from gcs.setpoint_tools import TrackProfile
from gcs.watch import WatchState, render
from mavlink_dialect import mavlink
from mavlink_dialect.fields import text_of
from mavlink_dialect.links import make_codec
from mavlink_dialect.statustext import StatusTextAssembler
from mavlink_dialect.tlog import read_tlog
from sitl.processes import free_udp_port
from sitl.scenarios import Reference

CLI_TIMEOUT_S = 40.0


# ----------------------------------------------------------------------------- the stack
@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveStack]:
    s = LiveStack(tmp_path_factory.mktemp("aplog"))
    try:
        yield s
    finally:
        s.close()


def gcs(*args: str, timeout: float = CLI_TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gcs", *args], capture_output=True,
                          text=True, timeout=timeout)


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


def since(records: list[Any], t_us: int) -> list[Any]:
    return [r for r in records if r.t_us >= t_us]


def vehicle_now_us(s: LiveStack) -> int:
    return s.log()[-1].t_us


def euler_deg(q: Any) -> np.ndarray:
    return np.degrees(quat.to_euler_zyx(np.asarray(q, dtype=float)))


# ----------------------------------------------------------------------------- pure parts
def test_track_profile_sine_is_the_scenario_reference() -> None:
    p = TrackProfile("yaw", 9.0, 9.0, 30.0, "sine")
    ref = Reference(offset_deg=(0.0, 0.0, 9.0), amplitude_deg=(0.0, 0.0, 9.0), period_s=30.0)
    for t in (0.0, 3.0, 7.5, 22.5, 31.0):
        assert p.euler_deg(t) == pytest.approx(ref.euler_deg(t), abs=1e-12)
        assert p.quaternion(t) == pytest.approx(tuple(ref.quaternion(t)), abs=1e-12)
    assert p.euler_deg(7.5)[2] == pytest.approx(18.0)


def test_track_profile_step() -> None:
    p = TrackProfile("pitch", 2.0, 5.0, 4.0, "step")
    assert p.euler_deg(0.0) == (0.0, 7.0, 0.0)
    assert p.euler_deg(1.99) == (0.0, 7.0, 0.0)
    assert p.euler_deg(2.0) == (0.0, -3.0, 0.0)
    assert p.euler_deg(4.5) == (0.0, 7.0, 0.0)


def test_euler_quaternion() -> None:
    q = quat.from_euler_deg((10.0, -20.0, 30.0))
    assert euler_deg(q) == pytest.approx([10.0, -20.0, 30.0])


def test_statustext_chunks_are_joined() -> None:
    a = StatusTextAssembler()
    m = mavlink.MAVLink_statustext_message
    assert a.add(m(6, b"short")) == (6, "short")
    first = b"x" * 50
    assert a.add(m(4, first, 7, 0)) is None
    assert a.add(m(4, b"tail", 7, 1)) == (4, "x" * 50 + "tail")


def test_render_is_pure_and_shows_everything() -> None:
    state = WatchState()
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 128 | 1, 4 << 16 | 3 << 24, 4, 3)
    hb._header = mavlink.MAVLink_header(0, srcSystem=3, srcComponent=1)
    state.update(hb)
    q = quat.from_euler_deg((12.5, -7.25, 33.0))
    state.update(mavlink.MAVLink_attitude_quaternion_message(0, *q, 0.1, -0.2, 0.3, [0] * 4))
    state.update(mavlink.MAVLink_ba_controller_status_message(
        0, [0.5, -0.01, 0.02], [0.4, -0.01, 0.02], 1, 2, 0.075, 0.5, 0.0131, 0.0125, 0.0142,
        0.0003, 7, 1234))
    state.update(mavlink.MAVLink_actuator_output_status_message(0, 4, [0.51, 0.52, 0.53, 0.54]
                                                                 + [0.0] * 28))
    state.update(mavlink.MAVLink_statustext_message(4, b"sim: lift-off"))
    console = Console(width=120, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    console.print(render(state))
    text = console.export_text()
    for needle in ("system 3", "mode AUTO.LOITER", "ARMED", "12.50", "-7.25", "33.00",
                   "5.73", "-11.46", "17.19",  # rates, deg/s
                   "0.5000", "0.4000", "0.510", "0.540", "13.100", "12.500", "14.200",
                   "0.300", "1234", "AHRS watchdog", "[WARN] sim: lift-off",
                   f"{q[0]:+.5f}"):
        assert needle in text, needle
    assert render(state) is not render(state)  # a new renderable each time, state unchanged
    assert state.messages == 5


# ----------------------------------------------------------------------------- a fake vehicle
class FakeVehicle:
    """A UDP peer that sends HEARTBEATs and answers every COMMAND_LONG with ``result``."""

    def __init__(self, port: int, result: int, *, system_id: int = 7) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.target = ("127.0.0.1", port)
        self.codec = make_codec(system_id, 1)
        self.result = result
        self.commands: list[Any] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        last = 0.0
        while not self.stop.is_set():
            if time.monotonic() - last > 0.2:
                hb = mavlink.MAVLink_heartbeat_message(2, 12, 0, 7 << 16, 3, 3)
                self.sock.sendto(hb.pack(self.codec), self.target)
                last = time.monotonic()
            try:
                data, addr = self.sock.recvfrom(4096)
            except TimeoutError:
                continue
            for msg in self.codec.parse_buffer(data) or ():
                if msg.get_type() == "COMMAND_LONG":
                    self.commands.append(msg)
                    text = mavlink.MAVLink_statustext_message(4, b"fake: refused for a test")
                    ack = mavlink.MAVLink_command_ack_message(msg.command, self.result, 0, 0,
                                                              255, 190)
                    self.sock.sendto(text.pack(self.codec) + ack.pack(self.codec), addr)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.sock.close()


@pytest.mark.parametrize("args", [
    ["arm"], ["disarm", "--force"], ["mode", "hold"],
    ["disturb", "--torque", "0.1,0,0", "--duration", "1", "--via", "command"],
])
def test_refused_command_exits_1(args: list[str]) -> None:
    port = free_udp_port()
    fake = FakeVehicle(port, mavlink.MAV_RESULT_DENIED)
    try:
        r = gcs(*args, "--connect", f"udp:127.0.0.1:{port}", "--timeout", "5")
    finally:
        fake.close()
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "DENIED" in r.stdout and "fake: refused for a test" in r.stdout
    assert fake.commands and fake.commands[0].target_system == 7


def test_system_id_picks_the_vehicle() -> None:
    port = free_udp_port()
    other = FakeVehicle(port, mavlink.MAV_RESULT_DENIED, system_id=7)
    wanted = FakeVehicle(port, mavlink.MAV_RESULT_ACCEPTED, system_id=9)
    try:
        time.sleep(0.3)
        r = gcs("arm", "--connect", f"udp:127.0.0.1:{port}", "--system-id", "9",
                "--timeout", "5")
    finally:
        other.close()
        wanted.close()
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert wanted.commands and all(c.target_system == 9 for c in wanted.commands)
    r = gcs("arm", "--connect", f"udp:127.0.0.1:{free_udp_port()}", "--timeout", "0.5",
            "--system-id", "9")
    assert r.returncode == 1 and "system 9" in one_line_error(r)


# ----------------------------------------------------------------------------- bad use
@pytest.mark.parametrize("args", [
    ["attitude", "--roll", "x"],
    ["attitude", "--thrust", "1.5"],
    ["attitude", "--rate-hz", "0"],
    ["track", "--axis", "side", "--amplitude", "1", "--period", "2"],
    ["track", "--axis", "yaw", "--amplitude", "1"],
    ["track", "--axis", "yaw", "--amplitude", "1", "--period", "-2"],
    ["disturb", "--torque", "1,2", "--duration", "1"],
    ["disturb", "--torque", "1,2,3"],
    ["disturb", "--torque", "1,2,nan", "--duration", "1"],
    ["disturb", "--torque", "0,0,0", "--duration", "1", "--frame", "up"],
    ["disturb", "--torque", "0,0,0", "--duration", "1", "--via", "command", "--at", "3"],
    ["disturb", "--torque", "0,0,0", "--duration", "1", "--via", "command",
     "--after-release", "0"],
    ["disturb", "--torque", "0,0,0", "--duration", "1", "--at", "3", "--after-release", "0"],
    ["disturb", "--torque", "0,0,0", "--duration", "1", "--after-release", "-1"],
    ["disturb", "--torque", "0,0,0", "--duration", "1", "--after-release", "1e20"],
    ["disturb", "--torque", "0,0,0", "--duration", "1", "--at", "1e20"],
    ["disturb", "--torque", "1e39,0,0", "--duration", "1"],
    ["disturb", "--torque", "0,0,0", "--duration", "1e39"],
    ["attitude", "--roll", "400"], ["attitude", "--pitch", "-90.5"],
    ["mode", "flying"],
    ["param"], ["param", "frob"], ["param", "set", "ATT_KAPPA"],
    ["watch", "--duration", "-1"],
    ["arm", "--system-id", "0"],
    ["arm", "--connect", "tcp:127.0.0.1:5760"],
    ["arm", "--connect", "udp:127.0.0.1:99999"],
    ["record"],
    ["plot", "x.tlog"],
    ["check-replay", "x.tlog", "--tolerance", "-1"],
    ["nosuchcommand"],
])
def test_bad_arguments_exit_2_with_one_line(args: list[str],
                                           capsys: pytest.CaptureFixture[str]) -> None:
    # in process (fast); the same path as ``python -m gcs``, checked once below
    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert code == 2, (args, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gcs"), err


def test_bad_arguments_as_a_process() -> None:
    r = gcs("disturb", "--torque", "1,2", "--duration", "1")
    assert r.returncode == 2
    assert "expected 3 comma-separated finite numbers" in one_line_error(r)


def test_no_vehicle_exits_1_with_one_line() -> None:
    port = free_udp_port()
    t0 = time.monotonic()
    r = gcs("arm", "--connect", f"udp:127.0.0.1:{port}", "--timeout", "0.5")
    assert r.returncode == 1
    assert f"no vehicle heartbeat from udp:127.0.0.1:{port} within" in one_line_error(r)
    assert time.monotonic() - t0 < 10
    far = free_udp_port()  # udpout: the message names the endpoint given, not our own port
    r = gcs("arm", "--connect", f"udpout:127.0.0.1:{far}", "--timeout", "0.5")
    assert r.returncode == 1
    assert f"no vehicle heartbeat from udp:127.0.0.1:{far} (listening on udp:127.0.0.1:" \
        in one_line_error(r), one_line_error(r)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        r = gcs("watch", "--once", "--connect", f"udp:127.0.0.1:{busy.getsockname()[1]}")
    assert r.returncode == 1 and "cannot listen" in one_line_error(r)


# ----------------------------------------------------------------------------- real stack
def test_watch_once_and_duration(stack: LiveStack) -> None:
    r = gcs("watch", "--once", *stack.connect)
    assert r.returncode == 0, r.stderr
    for needle in ("system 1", "mode STABILIZED", "angle (deg)", "rate (deg/s)",
                   "torque law", "torque sat", "motors", "control loop", "q = [+"):
        assert needle in r.stdout, needle
    t0 = time.monotonic()
    r = gcs("watch", "--duration", "1.5", *stack.connect)
    assert r.returncode == 0, r.stderr
    assert 1.5 <= time.monotonic() - t0 < 20
    assert "mode STABILIZED" in r.stdout and "control loop" in r.stdout


def test_param_list_get_set(stack: LiveStack) -> None:
    r = gcs("param", "list", *stack.connect)
    assert r.returncode == 0, r.stderr
    rows = {line.split()[0]: line.split()[1:] for line in r.stdout.splitlines()}
    vehicle = load_vehicle()
    assert list(rows) == list(ParamStore.for_airframe(vehicle).names)  # all, in index order
    assert rows["ATT_KAPPA"] == ["0.075", "REAL32"]
    assert rows["SYS_AUTOSTART"] == ["4001", "INT32"]  # byte-wise INT32 decoded
    assert rows["ATT_SIGN_SEL"] == ["1", "INT32"]
    r = gcs("param", "get", "ATT_GMAX_Z", *stack.connect)
    assert r.returncode == 0 and r.stdout.split() == ["ATT_GMAX_Z", "0.15", "REAL32"]

    r = gcs("param", "set", "COM_OF_LOSS_T", "0.7", *stack.connect)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert r.stdout.split()[:2] == ["COM_OF_LOSS_T", "0.7"]
    r = gcs("param", "set", "ATT_SIGN_SEL", "0", *stack.connect)
    assert r.returncode == 0 and r.stdout.split()[:2] == ["ATT_SIGN_SEL", "0"]
    names = [(text_of(rec.msg.param_id), rec.msg.param_value) for rec in stack.log()
             if rec.msg.get_type() == "PARAM_SET"]
    assert ("ATT_SIGN_SEL", 0.0) in names and ("COM_OF_LOSS_T", pytest.approx(0.7)) in names
    assert gcs("param", "set", "ATT_SIGN_SEL", "1", *stack.connect).returncode == 0
    assert gcs("param", "set", "COM_OF_LOSS_T", "0.5", *stack.connect).returncode == 0

    r = gcs("param", "set", "ATT_KAPPA", "0.5", *stack.connect)  # breaks Theorem 1
    assert r.returncode == 1
    assert "refused: ATT_KAPPA stays 0.075" in r.stdout and "Theorem 1" in r.stdout
    r = gcs("param", "set", "SYS_AUTOSTART", "4002", *stack.connect)  # read-only
    assert r.returncode == 1 and "stays 4001" in r.stdout
    r = gcs("param", "set", "SIM_TWIST_TIME", "1.5", *stack.connect)  # INT32
    assert r.returncode == 2 and "not an integer" in one_line_error(r)
    r = gcs("param", "get", "NO_SUCH_PARAM", *stack.connect)
    assert r.returncode == 1 and "unknown parameter" in one_line_error(r)


def test_arm_mode_disarm(stack: LiveStack) -> None:
    r = gcs("arm", *stack.connect)
    assert r.returncode == 0 and "ARM: ACCEPTED" in r.stdout, (r.stdout, r.stderr)
    r = gcs("mode", "offboard", *stack.connect)  # no setpoint stream: refused
    assert r.returncode == 1
    assert "TEMPORARILY_REJECTED" in r.stdout and "OFFBOARD needs" in r.stdout
    r = gcs("mode", "hold", *stack.connect)
    assert r.returncode == 0 and "MODE AUTO.LOITER: ACCEPTED" in r.stdout
    r = gcs("watch", "--once", *stack.connect)
    assert "mode AUTO.LOITER" in r.stdout and "ARMED" in r.stdout
    assert gcs("mode", "STABILIZED", *stack.connect).returncode == 0
    r = gcs("disarm", "--force", *stack.connect)
    assert r.returncode == 0 and "DISARM: ACCEPTED" in r.stdout
    r = gcs("watch", "--once", *stack.connect)
    assert "mode STABILIZED" in r.stdout and "disarmed" in r.stdout
    commands = [(rec.msg.command, rec.msg.param1, rec.msg.param2, rec.msg.param3)
                for rec in stack.log() if rec.msg.get_type() == "COMMAND_LONG"]
    assert (176, 1.0, 4.0, 3.0) in commands  # DO_SET_MODE custom, AUTO, LOITER
    assert (400, 0.0, 21196.0, 0.0) in commands  # forced disarm


def test_attitude_without_offboard_says_the_vehicle_did_not_follow(stack: LiveStack) -> None:
    assert gcs("mode", "STABILIZED", *stack.connect).returncode == 0
    r = gcs("attitude", "--roll", "5", "--duration", "1", *stack.connect)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "stayed in STABILIZED, not OFFBOARD" in r.stderr and "--offboard" in r.stderr
    r = gcs("attitude", "--roll", "400", "--duration", "1", *stack.connect)  # 40 deg? no
    assert r.returncode == 2 and "must be within -180..180 deg" in one_line_error(r)


def test_attitude_offboard_is_flown(stack: LiveStack) -> None:
    assert gcs("arm", *stack.connect).returncode == 0
    t0 = vehicle_now_us(stack)
    r = gcs("attitude", "--roll", "10", "--pitch", "-5", "--yaw", "20", "--thrust", "0.6",
            "--duration", "3", "--offboard", *stack.connect)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "MODE OFFBOARD: ACCEPTED" in r.stdout
    # the tool says what the vehicle reached, from its ATTITUDE_QUATERNION
    reached = re.search(r"attitude reached: roll ([-\d.]+), pitch ([-\d.]+), yaw ([-\d.]+) "
                        r"deg; error ([\d.]+) deg at the end", r.stdout)
    assert reached is not None, r.stdout
    assert [float(v) for v in reached.groups()[:3]] == pytest.approx([10, -5, 20], abs=2.5)
    assert float(reached.group(4)) < 2.5
    log = since(stack.log(), t0)
    setpoints = [m.msg for m in log if m.msg.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(setpoints) >= 40  # 20 Hz for 3 s
    assert setpoints[-1].q == pytest.approx(quat.from_euler_deg((10, -5, 20)), abs=1e-6)
    assert setpoints[-1].thrust == pytest.approx(0.6)
    assert setpoints[-1].type_mask == 7  # rates ignored, thrust given
    targets = [m for m in log if m.msg.get_type() == "ATTITUDE_TARGET"
               and m.msg.get_srcComponent() == 1]
    tracked = [m for m in targets if m.msg.q == pytest.approx(setpoints[-1].q, abs=1e-6)]
    assert len(tracked) > 100  # the law tracked it for more than 1.3 s at 76 Hz
    last_tracked = tracked[-1].t_us
    truth = [m.msg for m in log if m.msg.get_type() == "HIL_STATE_QUATERNION"
             and m.t_us <= last_tracked]
    assert euler_deg(truth[-1].attitude_quaternion) == pytest.approx([10, -5, 20], abs=2.5)
    gcs("disarm", "--force", *stack.connect)


def test_track_sine_and_step(stack: LiveStack) -> None:
    t0 = vehicle_now_us(stack)
    r = gcs("track", "--axis", "yaw", "--offset", "9", "--amplitude", "9", "--period", "30",
            "--duration", "2", *stack.connect)
    assert r.returncode == 0, r.stderr
    assert "attitude reached: roll" in r.stdout and "over the last 1 s" in r.stdout
    yaw = [euler_deg(m.msg.q)[2] for m in since(stack.log(), t0)
           if m.msg.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(yaw) >= 30
    assert yaw[0] == pytest.approx(9.0, abs=0.1)
    assert 8.9 <= min(yaw) and max(yaw) <= 9.0 + 9.0 * math.sin(2 * math.pi * 2.5 / 30)
    assert np.all(np.diff(yaw) > 0)  # the first quarter period: rising
    t1 = vehicle_now_us(stack)
    r = gcs("track", "--axis", "pitch", "--amplitude", "4", "--period", "1", "--profile",
            "step", "--duration", "1.6", "--rate-hz", "25", *stack.connect)
    assert r.returncode == 0, r.stderr
    pitch = [euler_deg(m.msg.q)[1] for m in since(stack.log(), t1)
             if m.msg.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(pitch) >= 30
    assert np.all(np.abs(np.abs(pitch) - 4.0) < 1e-4)
    assert min(pitch) < 0 < max(pitch)


def test_disturb_message_and_command(stack: LiveStack) -> None:
    t0 = vehicle_now_us(stack)
    r = gcs("disturb", "--torque", "0.05,0,0", "--force", "0,0,-1", "--duration", "0.25",
            *stack.connect)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "sim: disturbance at t=" in r.stdout
    r = gcs("disturb", "--torque", "0,0.02,0", "--duration", "0.5", "--frame", "world",
            "--at", "1000", *stack.connect)
    assert r.returncode == 0 and "t=1000.000 s" in r.stdout, r.stdout
    r = gcs("disturb", "--torque", "0,0,0.3", "--duration", "0.2", "--via", "command",
            *stack.connect)
    assert r.returncode == 0 and "BA_DISTURBANCE command: ACCEPTED" in r.stdout, r.stdout
    r = gcs("disturb", "--torque", "0.01,0,0", "--duration", "0.1", "--after-release", "0.5",
            *stack.connect)  # held: "at release + 0.500 s"; flown: at the last release + 0.5
    assert r.returncode == 0 and "sim: disturbance at " in r.stdout, r.stdout
    to_sim = [m.msg for m in since(stack.log(), t0) if m.msg.get_type() == "BA_DISTURBANCE"
              and m.msg.get_srcComponent() == 1]  # forwarded by the autopilot
    assert len(to_sim) == 4
    assert [d.time_base for d in to_sim] == [0, 0, 0, mavlink.BA_DISTURBANCE_TIME_BASE_RELEASE]
    assert to_sim[3].start_time_usec == 500_000
    for d, torque in zip(to_sim, ([0.05, 0, 0], [0, 0.02, 0], [0, 0, 0.3], [0.01, 0, 0]),
                         strict=True):
        assert list(d.torque_nm) == pytest.approx(torque)
    assert list(to_sim[0].force_n) == [0.0, 0.0, -1.0]
    assert to_sim[1].frame == 1 and to_sim[1].start_time_usec == 1_000_000_000
    assert to_sim[2].duration_s == pytest.approx(0.2)


def test_record_and_replay(stack: LiveStack, tmp_path: Path) -> None:
    out = tmp_path / "sub" / "mavlink_dialect.tlog"
    wall0 = time.time()
    r = gcs("record", str(out), "--duration", "2", *stack.connect)
    wall1 = time.time()
    assert r.returncode == 0, r.stderr
    warnings: list[str] = []
    records = list(read_tlog(out, on_warning=warnings.append))
    assert warnings == []
    kinds = {rec.msg.get_type() for rec in records}
    assert {"HEARTBEAT", "ATTITUDE_QUATERNION", "BA_CONTROLLER_STATUS", "PARAM_VALUE"} <= kinds
    assert all(wall0 * 1e6 <= rec.t_us <= wall1 * 1e6 for rec in records)
    assert [rec.t_us for rec in records] == sorted(rec.t_us for rec in records)
    assert f"recorded {len(records)} frames" in r.stdout

    # replay to another ground station: the same frames, at 4x
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "replay", str(out), "--to",
                             f"udp:127.0.0.1:{sock.getsockname()[1]}", "--speed", "4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        codec = make_codec(255, 190)
        received: list[Any] = []
        while len(received) < len(records):
            data = sock.recv(4096)
            received += [m for m in codec.parse_buffer(data) or ()
                         if m.get_type() != "BAD_DATA"]
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
        sock.close()
    assert proc.returncode == 0, err
    assert [bytes(m.get_msgbuf()) for m in received] == [rec.raw for rec in records]
    span = (records[-1].t_us - records[0].t_us) * 1e-6
    assert span / 4 - 0.2 <= time.monotonic() - t0 <= span / 4 + 5.0


def test_record_stops_cleanly_on_sigterm(stack: LiveStack, tmp_path: Path) -> None:
    out = tmp_path / "term.tlog"
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "record", str(out), *stack.connect],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while (not out.exists() or out.stat().st_size < 2000) and time.monotonic() < deadline:
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=20)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 0, stderr
    warnings: list[str] = []
    records = list(read_tlog(out, on_warning=warnings.append))
    assert warnings == [] and records
    assert f"recorded {len(records)} frames" in stdout
