"""``sitl serve --vehicles N``: N vehicles in one simulator process, each as its own server.

The peers are plain blocking sockets speaking our dialect (``make_codec``), in lockstep
(each answer is computed from the sample it answers), so the flights are deterministic and
a fleet vehicle's frames can be compared byte for byte with a separate ``sitl serve``.
"""

from __future__ import annotations

import re
import select
import socket
import subprocess
import sys
import time
from collections import deque
from typing import Any

import pytest
from support import free_tcp_port, one_line_error, run_module, stop_process

from mavlink_dialect import mavlink
from mavlink_dialect.links import make_codec
from sitl.server import REFUSED_TEXT

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP_FLAG = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
LISTENING = re.compile(r"^sitl serve: (?:system (\d+) )?listening on tcp:[\d.]+:(\d+)$")


class Peer:
    """One autopilot connection: every frame received kept as bytes, lockstep answers."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10.0)
        self.codec = make_codec(1, 1)
        self.pending: deque[Any] = deque()
        self.frames: list[bytes] = []

    def recv(self, timeout_s: float = 20.0) -> Any:
        """The next message; raises ConnectionError on a close, TimeoutError after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while not self.pending:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.sock], [], [], left)[0]:
                raise TimeoutError("nothing from the simulator")
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("closed by the simulator")
            for msg in self.codec.parse_buffer(data) or ():
                if msg.get_type() != "BAD_DATA":
                    self.pending.append(msg)
                    self.frames.append(bytes(msg.get_msgbuf()))
        return self.pending.popleft()

    def step(self) -> Any:
        """Read up to the next ATTITUDE_QUATERNION, answer it (armed); returns its HIL state."""
        hil = None
        while True:
            msg = self.recv()
            if msg.get_type() == "HIL_STATE_QUATERNION":
                hil = msg
            elif msg.get_type() == "ATTITUDE_QUATERNION":
                assert hil is not None
                # motor commands from the noisy sample: the noise changes the flight
                u = [0.62 + 0.2 * msg.q2, 0.62 - 0.2 * msg.q3, 0.62 - 0.2 * msg.q2,
                     0.62 + 0.2 * msg.q3]
                self.sock.sendall(mavlink.MAVLink_hil_actuator_controls_message(
                    hil.time_usec, u + [0.0] * 12, ARMED, LOCKSTEP_FLAG).pack(self.codec))
                return hil

    def close(self) -> None:
        self.sock.close()


class Serve:
    """A ``sitl serve`` child; its listening lines read: ``ports[system_id]``."""

    def __init__(self, *args: str, count: int = 1) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "sitl", "serve", "--port", "0",
                                      *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     stdin=subprocess.DEVNULL, text=True)
        self.ports: dict[int | None, int] = {}
        assert self.proc.stdout is not None
        while len(self.ports) < count:
            line = self.proc.stdout.readline()
            assert line, self.proc.communicate(timeout=10)
            m = LISTENING.match(line.strip())
            assert m, line
            self.ports[int(m.group(1)) if m.group(1) else None] = int(m.group(2))

    def stop(self) -> tuple[int, str]:
        """SIGTERM; the exit code and stderr."""
        code = stop_process(self.proc)
        assert self.proc.stderr is not None
        return code, self.proc.stderr.read()


@pytest.fixture
def serves() -> Any:
    started: list[Serve] = []
    yield started
    for s in started:
        stop_process(s.proc)


def test_each_vehicle_flies_as_a_separate_simulator(serves: list[Serve]) -> None:
    """Vehicle i of ``--vehicles 3 --seed 7 --system-id 4`` sends, for the same answers, the
    bytes a ``sitl serve --seed 7+i --system-id 4+i`` sends: all three flown at once."""
    common = ("--lockstep", "--duration", "2")
    fleet = Serve("--vehicles", "3", "--seed", "7", "--system-id", "4", *common, count=3)
    serves.append(fleet)
    alone = Serve("--seed", "8", "--system-id", "5", *common)
    serves.append(alone)
    assert sorted(fleet.ports) == [4, 5, 6] and len(set(fleet.ports.values())) == 3
    peers = {sid: Peer(port) for sid, port in fleet.ports.items()}
    single = Peer(alone.ports[None])
    last = {}
    for _ in range(120):  # 1.6 s: released, then flown on the noisy samples
        for sid, peer in peers.items():
            last[sid] = peer.step()
        single.step()
    assert peers[5].frames == single.frames  # every frame, sequence numbers included
    for sid, peer in peers.items():
        assert {f[5] for f in peer.frames} == {sid}  # the system id of each frame
    last_q = {sid: tuple(last[sid].attitude_quaternion) for sid in peers}
    assert len(set(last_q.values())) == 3  # three seeds, three flights
    for peer in (*peers.values(), single):
        peer.close()
    code, err = fleet.stop()
    assert code == 0 and "Traceback" not in err, err
    assert len(re.findall(r"^sitl serve: system \d stopped at", err, re.M)) == 3, err


def test_refusal_and_a_dead_autopilot_leave_the_others_flying(serves: list[Serve]) -> None:
    """A second autopilot on vehicle 2's port is refused while 1 and 3 fly; vehicle 1's
    autopilot gone, 2 and 3 go on; a new autopilot on 1 gets its current sample again."""
    fleet = Serve("--vehicles", "3", "--lockstep", count=3)
    serves.append(fleet)
    peers = {sid: Peer(port) for sid, port in fleet.ports.items()}
    for _ in range(5):
        for peer in peers.values():
            peer.step()
    intruder = Peer(fleet.ports[2])
    for _ in range(10):  # the others fly meanwhile (lockstep, one answer each)
        peers[1].step()
        peers[3].step()
    texts = []
    with pytest.raises(ConnectionError):
        while True:
            msg = intruder.recv()
            texts.append(msg.get_type() == "STATUSTEXT" and msg.text)
    assert REFUSED_TEXT in texts
    t2 = peers[2].step().time_usec  # vehicle 2 still served by its first autopilot
    t1 = peers[1].step().time_usec
    peers[1].close()
    for _ in range(20):
        t3 = peers[3].step().time_usec
        assert peers[2].step().time_usec > t2
    assert t3 > t1
    again = Peer(fleet.ports[1])  # served: the sample it was waiting with, again
    k1 = round(t1 * 76.0 / 1e6)
    assert again.step().time_usec == round((k1 + 1) / 76.0 * 1e6)
    for peer in (*peers.values(), again, intruder):
        peer.close()
    code, err = fleet.stop()
    assert code == 0, err
    assert re.search(r"system 2 stopped at .* 1 connections, 1 refused", err), err
    assert re.search(r"system 1 stopped at .* 2 connections, 0 refused", err), err


def test_real_time_one_timer_steps_every_connected_vehicle(serves: list[Serve]) -> None:
    """Real time: each connected vehicle gets one sample per period, its clock from its
    connection; a vehicle never connected does not advance."""
    fleet = Serve("--vehicles", "3", "--spin-ms", "0", count=3)
    serves.append(fleet)
    t0 = time.monotonic()  # before the connections: each vehicle's clock starts at its own
    peers = {sid: Peer(fleet.ports[sid]) for sid in (1, 3)}
    period_us = round(1e6 / 76.0)
    for peer in peers.values():
        times = [peer.step().time_usec for _ in range(40)]
        wall_us = (time.monotonic() - t0) * 1e6
        steps = {round((b - a) / period_us) for a, b in zip(times, times[1:], strict=False)}
        assert steps <= {1, 2, 3, 4}, steps  # one period per sample, bursts when late
        assert times[-1] > times[0]
        # real time: simulated time (0 at the connection) never runs ahead of the wall clock
        # since then (a busy machine only makes it lag)
        assert times[-1] <= wall_us + period_us, (times[-1], wall_us)
    for peer in peers.values():
        peer.close()
    code, err = fleet.stop()
    assert code == 0, err
    assert re.search(r"system 2 stopped at t=0\.000 s after 0 periods: 0 connections", err), err


@pytest.mark.parametrize("args", [("--vehicles", "10"), ("--speed", "10")],
                         ids=["10-vehicles", "speed-10"])
def test_short_real_time_periods_still_read_commands_and_signals(
        serves: list[Serve], args: tuple[str, ...]) -> None:
    """Periods shorter than the 2 ms spin (10 vehicles' phases: 1.3 ms; --speed 10: 1.3 ms)
    still give the event loop its turn: a command is answered, SIGTERM ends the process."""
    sim = Serve(*args, count=10 if "--vehicles" in args else 1)
    serves.append(sim)
    peer = Peer(sim.ports[1] if 1 in sim.ports else sim.ports[None])
    peer.sock.sendall(mavlink.MAVLink_command_long_message(
        1, 0, 31000, 0, 0, 0, 0, 0, 0, 0, 0).pack(peer.codec))
    while (msg := peer.recv()).get_type() != "COMMAND_ACK":
        pass
    assert msg.command == 31000
    peer.close()
    code, err = sim.stop()
    assert code == 0, err


@pytest.mark.parametrize(("args", "says"), [
    (("--vehicles", "0"), "--vehicles must be 1..255, got 0"),
    (("--vehicles", "300"), "--vehicles must be 1..255, got 300"),
    (("--vehicles", "3", "--system-id", "254"), "system ids 254..256 go past 255"),
    (("--vehicles", "3", "--port", "65534"), "ports 65534..65536 go past 65535"),
    (("--in-phase",), "--in-phase is for --vehicles N"),
    (("--vehicles", "2", "--lockstep", "--in-phase"), "--in-phase is for real time"),
])
def test_bad_vehicle_counts_are_one_line_errors(args: tuple[str, ...], says: str) -> None:
    r = run_module("sitl", "serve", *args)
    assert r.returncode == 2
    line = one_line_error(r)
    assert line.startswith("sitl serve: error:") and says in line, line


def test_a_port_in_use_stops_the_fleet_with_one_line() -> None:
    """Vehicle 2's port taken: exit 1, one error line, nothing left listening."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1] - 1
        r = run_module("sitl", "serve", "--vehicles", "2", "--port", str(port))
    assert r.returncode == 1, r.stderr
    errors = [line for line in r.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize(("option", "simulators"), [((), 1), (("--sim-per-vehicle",), 3)])
def test_sitl_fleet_runs_one_simulator(option: tuple[str, ...], simulators: int,
                                       tmp_path: Any) -> None:
    """``sitl fleet --count 3``: one simulator process for the three vehicles (with the
    autopilots and the router, 5 processes instead of 7), or one each with
    ``--sim-per-vehicle``."""
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "fleet", "--count", "3", "--router",
                             "--zenoh-connect", ep, "--no-log", *option], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        lines = []
        while not lines or not lines[-1].startswith("fleet: 3 vehicles running"):
            line = proc.stdout.readline()
            assert line, proc.communicate(timeout=30)
            lines.append(line)
        sims = {m.group(1): m.group(2) for m in (
            re.search(r"vehicle (\d+): sim tcp:[\d.]+:\d+ \(pid (\d+)\)", x) for x in lines)
            if m}
        assert sorted(sims) == ["1", "2", "3"]
        assert len(set(sims.values())) == simulators
    finally:
        code = stop_process(proc, 30.0)
    assert code == 0, proc.stderr.read() if proc.stderr else ""
