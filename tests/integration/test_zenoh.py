"""MAVLink over Zenoh: key scheme, Zenoh link, gcs bridge, router and record, sitl fleet.

Every process test runs real processes (``gcs router``, ``sitl serve``, ``autopilot``,
``sitl fleet``, ``gcs bridge``, ``gcs record``) on 127.0.0.1 with a router on a free TCP
port and explicit endpoints (no multicast scouting).  The ground station of the Zenoh tests
is a plain Zenoh session plus our dialect's codec: it shares no MAVLink socket with the
vehicle.  The bridge test's ground station is an unmodified pymavlink ``mavutil`` client.
"""

from __future__ import annotations

import asyncio
import ctypes
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from autopilot import quaternion as quat
from mavlink_dialect import mavlink as M
from mavlink_dialect.frames import frame_header, split_frames
from mavlink_dialect.links import make_codec
from mavlink_dialect.tlog import read_tlog
from mavlink_dialect.zenoh.keys import (
    command_key,
    fleet_selector,
    message_name,
    parse_key,
    telemetry_key,
)
from mavlink_dialect.zenoh.link import ZenohLink
from mavlink_dialect.zenoh.node import ZenohNode
from mavlink_dialect.zenoh.options import ZenohOptions, endpoint_arg, prefix_arg
from sitl.processes import free_udp_port

pytestmark = pytest.mark.timeout(90)

ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
OFFBOARD = 6 << 16
RETRY = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5}
_libc = ctypes.CDLL(None, use_errno=True)


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _die_with_test() -> None:
    _libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG: never outlive the test process


class Proc:
    """A ``python -m ...`` child whose output lines are kept (read by a thread)."""

    def __init__(self, *args: str, cwd: Path | None = None) -> None:
        self.args = args
        self.proc = subprocess.Popen(
            [sys.executable, *args], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1, cwd=cwd,
            preexec_fn=_die_with_test)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip())
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_line(self, pattern: str, timeout_s: float = 45.0) -> re.Match[str]:
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    match = regex.search(line)
                    if match:
                        return match
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and seen == len(self.lines)):
                    raise AssertionError(f"{self.args[:3]}: no line {pattern!r}; output: "
                                         + " | ".join(self.lines[-30:]))
                self._cond.wait(min(left, 0.2))

    def text(self) -> str:
        with self._cond:
            return "\n".join(self.lines)

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def zenoh_vehicle(ep: str, procs: list[Proc], *autopilot_args: str) -> Proc:
    """``sitl serve`` and an autopilot (system 2) on Zenoh only, no UDP remote and no log:
    the simulator appended to ``procs``, the autopilot put first (stopped first)."""
    sim = Proc("-m", "sitl", "serve", "--port", "0", "--system-id", "2")
    procs.append(sim)
    sim_port = sim.wait_line(r"listening on tcp:[\d.]+:(\d+)").group(1)
    ap = Proc("-m", "autopilot", "--sim", f"tcp:127.0.0.1:{sim_port}", "--system-id", "2",
              "--gcs-local-port", "0", "--api-local-port", "0", "--no-gcs-remote",
              "--no-api-remote", "--no-log", "--zenoh", "--zenoh-connect", ep, *autopilot_args)
    procs.insert(0, ap)
    return ap


def wait_recorded(out_dir: Path, sysid: int, command: int, timeout_s: float,
                  check: Callable[[Any], bool] = lambda m: True) -> bool:
    """True once ``gcs record --zenoh``'s log of ``sysid`` holds a COMMAND_LONG ``command``.

    The router sends a recorder its samples with the publisher's congestion control (DROP):
    a recorder that lags on a busy machine can miss one, so a test resends until it is in.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for path in out_dir.glob(f"*-sys{sysid}.tlog"):
            try:
                records = list(read_tlog(path))
            except (OSError, ValueError):  # a record being written: read again
                records = []
            if any(r.msg.get_type() == "COMMAND_LONG" and r.msg.command == command
                   and check(r.msg) for r in records):
                return True
        time.sleep(0.1)
    return False


def start_router(port: int) -> Proc:
    router = Proc("-m", "gcs", "router", "--listen", f"tcp/127.0.0.1:{port}")
    router.wait_line(r"^router: listening")
    return router


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def wait_gone(pids: list[int], timeout_s: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = [p for p in pids if pid_alive(p)]
        if not alive:
            return []
        time.sleep(0.1)
    return [p for p in pids if pid_alive(p)]


class ZenohGcs:
    """A ground station that is a Zenoh session and our codec, nothing else."""

    def __init__(self, endpoint: str, prefix: str = "fleet") -> None:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("connect/retry", json.dumps(RETRY))
        self.prefix = prefix
        self.session = zenoh.open(cfg)
        self.codec = make_codec(255, 190)
        self._decoder = make_codec(255, 190)
        self.received: list[tuple[float, str, Any, bytes]] = []
        self.bad_keys: list[str] = []
        self._cond = threading.Condition()
        self._sub = self.session.declare_subscriber(f"{prefix}/*/*/*", self._on_sample)
        self._stream: threading.Thread | None = None
        self._stream_stop = threading.Event()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        frame = sample.payload.to_bytes()
        header = frame_header(frame)
        try:
            msg = self._decoder.decode(bytearray(frame))
        except Exception:
            msg = None
        with self._cond:
            parsed = parse_key(self.prefix, key)
            if msg is None or header is None or frame[0] != 0xFD \
                    or len(frame) != 12 + frame[1] + (13 if frame[2] & 1 else 0) \
                    or parsed != (header[0], header[1], msg.get_type()):
                self.bad_keys.append(key)
            if msg is not None:
                self.received.append((time.monotonic(), key, msg, frame))
            self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return len(self.received)

    def wait(self, pred: Callable[[str, Any], bool], timeout_s: float, since: int = 0) -> Any:
        deadline = time.monotonic() + timeout_s
        i = since
        with self._cond:
            while True:
                while i < len(self.received):
                    _, key, msg, _ = self.received[i]
                    i += 1
                    if pred(key, msg):
                        return msg
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError("timed out waiting on zenoh")
                self._cond.wait(left)

    def wait_type(self, sysid: int, kind: str, timeout_s: float, since: int = 0,
                  pred: Callable[[Any], bool] = lambda m: True) -> Any:
        key = f"{self.prefix}/{sysid}/1/{kind}"
        return self.wait(lambda k, m: k == key and pred(m), timeout_s, since)

    def send(self, sysid: int, msg: Any) -> None:
        self.session.put(command_key(self.prefix, sysid), msg.pack(self.codec))

    def command(self, sysid: int, command: int, *params: float, retries: int = 5) -> int:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for attempt in range(retries):
            mark = self.mark()
            self.send(sysid, M.MAVLink_command_long_message(sysid, 1, command, attempt, *p))
            try:
                ack = self.wait_type(sysid, "COMMAND_ACK", 1.5, mark,
                                     lambda m: m.command == command)
            except AssertionError:
                continue
            return int(ack.result)
        raise AssertionError(f"no COMMAND_ACK for {command} from {sysid}")

    def set_param(self, sysid: int, name: str, value: float) -> Any:
        for _ in range(5):
            mark = self.mark()
            self.send(sysid, M.MAVLink_param_set_message(sysid, 1, name.encode(), value,
                                                         M.MAV_PARAM_TYPE_REAL32))
            try:
                return self.wait_type(sysid, "PARAM_VALUE", 1.5, mark,
                                      lambda m: _text(m.param_id) == name)
            except AssertionError:
                continue
        raise AssertionError(f"no PARAM_VALUE {name} from {sysid}")

    def stream_setpoints(self, sysids: list[int], q: tuple[float, ...], rate_hz: float = 20.0
                         ) -> None:
        def run() -> None:
            while not self._stream_stop.is_set():
                for sysid in sysids:
                    self.send(sysid, M.MAVLink_set_attitude_target_message(
                        0, sysid, 1, 1 | 2 | 4 | 64, list(q), 0.0, 0.0, 0.0, 0.0))
                self._stream_stop.wait(1.0 / rate_hz)

        self._stream = threading.Thread(target=run, daemon=True)
        self._stream.start()

    def close(self) -> None:
        self._stream_stop.set()
        if self._stream is not None:
            self._stream.join(2)
        self.session.close()


def _text(raw: Any) -> str:
    text = raw.decode(errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.split("\x00", 1)[0]


def attitude_error_deg(msg: Any, q_ref: tuple[float, ...]) -> float:
    q = (msg.q1, msg.q2, msg.q3, msg.q4)
    return math.degrees(float(quat.geodesic_angle_rad(quat.error(q, q_ref))))


def fly_offboard(gcs: ZenohGcs, sysids: list[int], q_ref: tuple[float, ...]) -> None:
    """Setpoints streaming first, then DO_SET_MODE 1 6 0, then arm (each vehicle)."""
    for sysid in sysids:
        gcs.wait_type(sysid, "ATTITUDE_QUATERNION", 20)  # the AHRS runs
    gcs.stream_setpoints(sysids, q_ref)
    time.sleep(0.3)
    for sysid in sysids:
        assert gcs.command(sysid, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
        assert gcs.command(sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED


def wait_tracking(gcs: ZenohGcs, sysid: int, q_ref: tuple[float, ...], *, within_deg: float,
                  samples: int, timeout_s: float, since: int = 0) -> None:
    """``samples`` ATTITUDE_QUATERNION in a row within ``within_deg`` of the reference."""
    run = [0]

    def ok(m: Any) -> bool:
        run[0] = run[0] + 1 if attitude_error_deg(m, q_ref) < within_deg else 0
        return run[0] >= samples

    gcs.wait_type(sysid, "ATTITUDE_QUATERNION", timeout_s, since, ok)


# ----------------------------------------------------------------------------- in process
def test_key_scheme_and_frames() -> None:
    assert telemetry_key("fleet", 3, 1, "ATTITUDE_QUATERNION") == \
        "fleet/3/1/ATTITUDE_QUATERNION"
    assert command_key("fleet", 3) == "fleet/3/in"
    assert parse_key("fleet", "fleet/3/1/HEARTBEAT") == (3, 1, "HEARTBEAT")
    assert parse_key("fleet", "fleet/3/in") == (3, None, "in")
    assert parse_key("fleet", "other/3/1/HEARTBEAT") is None
    whole = zenoh.KeyExpr(fleet_selector("fleet", "ATTITUDE_QUATERNION", component_id=1))
    assert whole.intersects(zenoh.KeyExpr("fleet/3/1/ATTITUDE_QUATERNION"))
    assert not whole.intersects(zenoh.KeyExpr("fleet/3/in"))
    assert not zenoh.KeyExpr(fleet_selector("fleet")).intersects(zenoh.KeyExpr("fleet/3/in"))
    codec = make_codec(7, 1)
    a = M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(codec)
    b = M.MAVLink_ba_controller_status_message(1, [0] * 3, [0] * 3, 0, 0, 0.1, 0, 0, 0, 0, 0,
                                               0, 5).pack(codec)
    assert list(split_frames(b"\x00" + a + b + b[:5])) == [a, b]
    assert frame_header(b) == (7, 1, 61001)
    assert message_name(61001) == "BA_CONTROLLER_STATUS"


def test_options_defaults_and_errors(tmp_path: Path) -> None:
    cfg = ZenohOptions().config()
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("connect/retry"))["period_init_ms"] == 100
    router = ZenohOptions(mode="router").config("router")
    assert json.loads(router.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(router.get_json("connect/endpoints")) == []
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "peer", connect: { endpoints: ["tcp/127.0.0.1:1"] } }')
    from_file = ZenohOptions(config_file=f, connect=("tcp/127.0.0.1:2",)).config()
    assert json.loads(from_file.get_json("mode")) == "peer"
    assert json.loads(from_file.get_json("connect/endpoints")) == ["tcp/127.0.0.1:2"]
    (tmp_path / "bad.json5").write_text("{ mode: ")
    with pytest.raises(ValueError, match="zenoh configuration"):
        ZenohOptions(config_file=tmp_path / "bad.json5").config()
    for bad in ("foo", "tcp/127.0.0.1", "tcp/host:99999", "nope/1.2.3.4:5"):
        with pytest.raises(Exception, match="bad zenoh endpoint"):
            endpoint_arg(bad)
    for bad in ("", "a/*", "/a", "a//b", "a/"):
        with pytest.raises(Exception, match="bad key prefix"):
            prefix_arg(bad)


async def test_link_publishes_each_frame_and_delivers_on_the_loop_thread() -> None:
    """Two peer sessions (no router): frames out on their keys, frames in on the loop."""
    port = free_tcp_port()
    listen = ZenohOptions(mode="peer", listen=(f"tcp/127.0.0.1:{port}",))
    got: list[tuple[str, Any, bool]] = []
    main = threading.current_thread()
    link = ZenohLink("zenoh", 4, 1, lambda m, lk, a: got.append((m.get_type(), a,
                                                                     threading.current_thread()
                                                                     is main)),
                        node=ZenohNode(listen), prefix="lab/fleet")
    await link.open(wait_s=5)
    other = ZenohNode(ZenohOptions(mode="peer", connect=(f"tcp/127.0.0.1:{port}",)))
    seen: list[tuple[str, bytes]] = []
    other.subscribe("lab/fleet/4/*/*", lambda k, p: seen.append((k, p)))
    await other.start(wait_s=5)
    try:
        for _ in range(100):
            if link.connected and other.connected:
                break
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.5)  # declarations propagate
        codec = make_codec(4, 1)
        hb = M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(codec)
        sys_time = M.MAVLink_system_time_message(1, 2).pack(codec)
        link.send_bytes(hb + sys_time)  # several frames at once
        gcs = make_codec(255, 190)
        cmd = M.MAVLink_command_long_message(4, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs)
        other.put("lab/fleet/4/in", cmd + cmd)
        for _ in range(100):
            if len(seen) >= 2 and len(got) >= 2:
                break
            await asyncio.sleep(0.05)
    finally:
        await link.close()
        await other.close()
    assert sorted(seen) == sorted([("lab/fleet/4/1/HEARTBEAT", hb),
                                   ("lab/fleet/4/1/SYSTEM_TIME", sys_time)])
    assert got == [("COMMAND_LONG", None, True)] * 2


# ----------------------------------------------------------------------------- processes
def test_cli_errors_are_one_line_exit_2(tmp_path: Path) -> None:
    cases = [
        ["-m", "gcs", "bridge", "--zenoh-connect", "foo"],
        ["-m", "gcs", "router", "--listen", "tcp/127.0.0.1"],
        ["-m", "gcs", "record", "--zenoh"],
        ["-m", "gcs", "record", "--zenoh", "--out-dir", str(tmp_path),
         "--zenoh-config", str(tmp_path / "missing.json5")],
        ["-m", "sitl", "fleet", "--count", "0"],
        ["-m", "sitl", "fleet", "--count", "3", "--prefix", "a/*"],
        ["-m", "autopilot", "--zenoh-mode", "peer"],
        ["-m", "gcs", "record", "out.tlog", "--zenoh-connect", "tcp/127.0.0.1:7447"],
    ]
    procs = [subprocess.Popen([sys.executable, *c], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for c in cases]
    for case, proc in zip(cases, procs, strict=True):
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 2, (case, out, err)
        assert len(err.strip().splitlines()) == 1 and "error:" in err, (case, err)


def test_start_up_error_after_the_session_opened_exits(tmp_path: Path) -> None:
    """A start-up error once the Zenoh link is open: exit 1 with the error, no hang.

    zenoh-python 1.10 hangs in the interpreter's shutdown while a session still holds
    Python subscriber callbacks, so the autopilot closes its links on every way out of
    start-up (here: the flight log cannot be created, after the Zenoh link opened).
    """
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("")
    proc = subprocess.run(
        [sys.executable, "-m", "autopilot", "--sim", "tcp:127.0.0.1:1", "--gcs-local-port", "0",
         "--api-local-port", "0", "--no-gcs-remote", "--no-api-remote",
         "--log-dir", str(not_a_dir / "logs"), "--zenoh", "--zenoh-mode", "peer",
         "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"],
        stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, (proc.stdout, proc.stderr)
    assert proc.stderr.strip().splitlines()[-1].startswith("autopilot: error:"), proc.stderr
    assert str(not_a_dir) in proc.stderr


def test_node_closed_by_its_context_exits(tmp_path: Path) -> None:
    """``async with ZenohNode(...)``: an error with the session open and subscribed still exits."""
    script = tmp_path / "node_error.py"
    script.write_text(
        "import asyncio\n"
        "from mavlink_dialect.zenoh.node import ZenohNode\n"
        "from mavlink_dialect.zenoh.options import ZenohOptions\n"
        "async def main() -> None:\n"
        f"    options = ZenohOptions(mode='peer', listen=('tcp/127.0.0.1:{free_tcp_port()}',))\n"
        "    async with ZenohNode(options) as node:\n"
        "        node.subscribe('a/**', lambda key, payload: None)\n"
        "        await node.start(wait_s=30)\n"
        "        assert node.session is not None\n"
        "        print('open', flush=True)\n"
        "        raise RuntimeError('start-up failed')\n"
        "asyncio.run(main())\n")
    proc = subprocess.run([sys.executable, str(script)], cwd=Path(__file__).parents[2],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=60)
    assert proc.stdout == "open\n", proc.stderr
    assert proc.returncode == 1 and "RuntimeError: start-up failed" in proc.stderr


def test_vehicle_flown_over_zenoh_only(tmp_path: Path) -> None:
    """No MAVLink socket in common: arm, OFFBOARD, attitude reached, a parameter set."""
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs = [start_router(port)]
    gcs = None
    try:
        ap = zenoh_vehicle(ep, procs)
        line = ap.wait_line(r"^autopilot: system 2.*").group(0)
        assert "-> none" in line and "zenoh fleet/2 (client, connect " + ep in line
        gcs = ZenohGcs(ep)
        hb = gcs.wait_type(2, "HEARTBEAT", 20)
        assert not hb.base_mode & ARMED
        q_ref = quat.from_euler_deg((10.0, -5.0, 0.0))
        fly_offboard(gcs, [2], q_ref)
        mark = gcs.mark()
        gcs.wait_type(2, "HEARTBEAT", 5, mark,
                      lambda m: bool(m.base_mode & ARMED) and m.custom_mode == OFFBOARD)
        wait_tracking(gcs, 2, q_ref, within_deg=2.0, samples=10, timeout_s=15, since=mark)
        echo = gcs.set_param(2, "COM_OF_LOSS_T", 0.8)
        assert echo.param_value == pytest.approx(0.8, abs=1e-6)
        # a disturbance command, and a stream rate changed for the Zenoh link only
        assert gcs.command(2, M.MAV_CMD_BA_DISTURBANCE, 0.05, 0, 0, 0, 0, 0, 0.1) == \
            M.MAV_RESULT_ACCEPTED
        assert gcs.command(2, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SYSTEM_TIME,
                           100_000) == M.MAV_RESULT_ACCEPTED
        gcs.wait_type(2, "SYSTEM_TIME", 5)
        assert gcs.bad_keys == []
        keys = {k for _, k, _, _ in gcs.received}
        assert {"fleet/2/1/ATTITUDE_QUATERNION", "fleet/2/1/BA_CONTROLLER_STATUS",
                "fleet/2/1/COMMAND_ACK", "fleet/2/1/PARAM_VALUE"} <= keys
    finally:
        if gcs is not None:
            gcs.close()
        codes = [p.stop() for p in procs]
    assert codes[0] == 0, procs[0].text()


def _fleet_pids(fleet: Proc) -> list[int]:
    pids = []
    for line in fleet.lines:
        m = re.search(r"vehicle \d+: .*\(pid (\d+)\), autopilot pid (\d+)", line)
        if m:
            pids += [int(m.group(1)), int(m.group(2))]
    return pids


@pytest.fixture
def fleet5(tmp_path: Path) -> Iterator[tuple[str, Proc]]:
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    fleet = Proc("-m", "sitl", "fleet", "--count", "5", "--router", "--zenoh-connect", ep,
                 "--no-log", cwd=tmp_path)
    try:
        fleet.wait_line(r"^fleet: 5 vehicles running", 75)
        yield ep, fleet
    finally:
        pids = _fleet_pids(fleet)
        code = fleet.stop()
        assert code == 0, fleet.text()
        assert "fleet: stopped" in fleet.text()
        assert len(pids) == 10 and wait_gone(pids) == []


def test_fleet_of_5_behind_the_bridge(fleet5: tuple[str, Proc], tmp_path: Path) -> None:
    """pymavlink on the bridge's UDP side sees 5 systems and arms vehicle 3 alone; the
    fleet is recorded from Zenoh, one tlog per vehicle."""
    from pymavlink import mavutil

    ep, _ = fleet5
    gcs_port = free_udp_port()
    bridge = Proc("-m", "gcs", "bridge", "--zenoh-connect", ep, "--remote",
                  f"udp:127.0.0.1:{gcs_port}")
    record = Proc("-m", "gcs", "record", "--zenoh", "--zenoh-connect", ep, "--out-dir",
                  str(tmp_path / "rec"))
    conn = None
    try:
        bridge.wait_line(r"^bridge: zenoh fleet/\*")
        record.wait_line(r"^record: zenoh")
        # The line comes after at most 1 s of waiting for the session, which may open later
        # (a loaded machine): commands are sent once the recorder hears every vehicle.
        deadline = time.monotonic() + 30
        while len(list((tmp_path / "rec").glob("*.tlog"))) < 5 and time.monotonic() < deadline:
            time.sleep(0.05)
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255,
                                          source_component=190)
        armed: dict[int, bool] = {}
        deadline = time.monotonic() + 30
        while len(armed) < 5 and time.monotonic() < deadline:
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcComponent() == 1:
                armed[msg.get_srcSystem()] = bool(msg.base_mode & ARMED)
        assert armed == dict.fromkeys(range(1, 6), False)
        result = None
        for attempt in range(5):
            conn.mav.command_long_send(3, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, attempt,
                                       1, 0, 0, 0, 0, 0, 0)
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
                if ack is not None and ack.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
                    assert ack.get_srcSystem() == 3
                    result = ack.result
                    break
            if result is not None:
                break
        assert result == M.MAV_RESULT_ACCEPTED
        armed = {}
        deadline = time.monotonic() + 10
        while (len(armed) < 5 or not armed.get(3)) and time.monotonic() < deadline:
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcComponent() == 1:
                armed[msg.get_srcSystem()] = bool(msg.base_mode & ARMED)
        assert armed == {1: False, 2: False, 3: True, 4: False, 5: False}
        for attempt in range(5):  # the arm in vehicle 3's log (again if the recorder lagged)
            if wait_recorded(tmp_path / "rec", 3, M.MAV_CMD_COMPONENT_ARM_DISARM, 2.0):
                break
            conn.mav.command_long_send(3, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, attempt,
                                       1, 0, 0, 0, 0, 0, 0)  # armed already: ACCEPTED again
    finally:
        if conn is not None:
            conn.close()
        assert bridge.stop() == 0, bridge.text()
        assert record.stop() == 0, record.text()
    assert re.search(r"bridge: \d+ frames to udp, \d+ to zenoh .*vehicles \[1, 2, 3, 4, 5\]",
                     bridge.text()), bridge.text()
    logs = sorted((tmp_path / "rec").glob("*.tlog"))
    assert [re.search(r"sys(\d)\.tlog$", p.name).group(1) for p in logs] == list("12345")
    for i, path in enumerate(logs, start=1):
        records = list(read_tlog(path))
        sources = {r.msg.get_srcSystem() for r in records}
        assert sources <= {i, 255}, (path, sources)
        types = {r.msg.get_type() for r in records if r.msg.get_srcSystem() == i}
        assert {"HEARTBEAT", "ATTITUDE_QUATERNION", "PARAM_VALUE"} <= types
        commands = [r.msg for r in records if r.msg.get_type() == "COMMAND_LONG"]
        assert bool(commands) == (i == 3)
        assert all(c.target_system == 3 for c in commands)


def test_record_started_before_its_router_says_when_it_records(tmp_path: Path) -> None:
    """``gcs record --zenoh`` with no router yet: its first line says it is not recording
    yet, and a second line says so once the session opens."""
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    record = Proc("-m", "gcs", "record", "--zenoh", "--zenoh-connect", ep, "--out-dir",
                  str(tmp_path / "rec"))
    router = None
    try:
        line = record.wait_line(r"^record: zenoh fleet/\*.*$").group(0)
        assert "session not open yet" in line, line
        assert "session open, recording" not in record.text()
        router = start_router(port)
        record.wait_line(r"^record: zenoh session open, recording", 30)
    finally:
        code = record.stop()
        if router is not None:
            router.stop()
    assert code == 0, record.text()
    assert "recorded 0 frames" in record.text(), record.text()


def test_router_lost_for_2_s(tmp_path: Path) -> None:
    """Vehicles keep flying on their last references while the router is gone; telemetry
    and commands resume when it is back, nothing restarted.  Then the fleet is killed
    with SIGKILL: its children stop too."""
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = start_router(port)
    udp_port = free_udp_port()  # vehicle 2's UDP ground station (--gcs-base-port)
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", udp_port))
    udp.settimeout(0.2)
    udp_frames: list[tuple[float, int, int]] = []
    udp_stop = threading.Event()

    def listen_udp() -> None:
        while not udp_stop.is_set():
            try:
                data = udp.recv(65536)
            except TimeoutError:
                continue
            now = time.monotonic()
            for frame in split_frames(data):
                header = frame_header(frame)
                if header is not None:
                    udp_frames.append((now, header[0], header[2]))

    udp_thread = threading.Thread(target=listen_udp, daemon=True)
    udp_thread.start()
    fleet = Proc("-m", "sitl", "fleet", "--count", "2", "--zenoh-connect", ep, "--no-log",
                 "--gcs-base-port", str(udp_port - 1), cwd=tmp_path)
    gcs = None
    try:
        fleet.wait_line(r"^fleet: 2 vehicles running", 60)
        gcs = ZenohGcs(ep)
        q_ref = quat.from_euler_deg((0.0, 8.0, 20.0))
        for sysid in (1, 2):  # the references outlive a lost link for a while
            assert gcs.set_param(sysid, "COM_OF_LOSS_T", 8.0).param_value == 8.0
        fly_offboard(gcs, [1, 2], q_ref)
        for sysid in (1, 2):
            wait_tracking(gcs, sysid, q_ref, within_deg=2.0, samples=10, timeout_s=15)
        before = {s: gcs.wait_type(s, "BA_CONTROLLER_STATUS", 5, gcs.mark()) for s in (1, 2)}
        router.stop(signal.SIGKILL)
        t_lost = time.monotonic()
        time.sleep(2.0)
        t_back = time.monotonic()
        router = start_router(port)
        mark = gcs.mark()
        for sysid in (1, 2):
            gcs.wait_type(sysid, "ATTITUDE_QUATERNION", 10, mark)
        resumed_s = time.monotonic() - t_back
        outage = [r for r in gcs.received if t_lost + 0.1 < r[0] < t_back]
        assert outage == []  # nothing came through while the router was down
        # ... while vehicle 2's UDP link went on as usual (ATTITUDE at 15 Hz)
        udp_outage = [f for f in udp_frames if t_lost < f[0] < t_back]
        assert {sysid for _, sysid, _ in udp_outage} == {2}
        # (30 expected in 2 s; a third of them is "went on" whatever the machine's load)
        assert sum(msgid == M.MAVLINK_MSG_ID_ATTITUDE for _, _, msgid in udp_outage) >= 10
        for sysid in (1, 2):
            hb = gcs.wait_type(sysid, "HEARTBEAT", 5, mark)
            assert hb.base_mode & ARMED and hb.custom_mode == OFFBOARD
            wait_tracking(gcs, sysid, q_ref, within_deg=2.0, samples=5, timeout_s=5,
                          since=mark)
            after = gcs.wait_type(sysid, "BA_CONTROLLER_STATUS", 5, mark)
            dt_s = (after.time_usec - before[sysid].time_usec) * 1e-6
            loops = after.loop_count - before[sysid].loop_count
            assert loops >= 0.9 * dt_s * 76.0, (loops, dt_s)  # the loop ran throughout
            # commands get through again
            assert gcs.set_param(sysid, "COM_OF_LOSS_T", 1.0).param_value == 1.0
        assert resumed_s < 5.0
        pids = _fleet_pids(fleet)
        assert len(pids) == 4
        fleet.stop(signal.SIGKILL)
        assert wait_gone(pids) == []  # PR_SET_PDEATHSIG: children are never orphaned
    finally:
        udp_stop.set()
        udp_thread.join(2)
        udp.close()
        if gcs is not None:
            gcs.close()
        fleet.stop()
        router.stop()
