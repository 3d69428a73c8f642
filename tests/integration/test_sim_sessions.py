"""The simulator keeps its first autopilot (defect 7): a second connection is refused.

Real ``sitl serve`` processes on 127.0.0.1.  The peers are plain sockets with our dialect's
parser (one flying as the autopilot, one as the hijacker), and real autopilot processes
(:class:`sitl.stack.Stack` and a second ``python -m autopilot`` on the same simulator).
"""

from __future__ import annotations

import asyncio
import select
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from gcs.client import GcsClient
from mavlink_dialect import mavlink
from mavlink_dialect.links import make_codec
from sitl.processes import free_udp_port, spawn
from sitl.server import REFUSED_TEXT
from sitl.stack import Stack

VEHICLE = load_vehicle()
PERIOD_US = 1e6 / VEHICLE.ahrs.rate_hz
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP


def t_us(k: int) -> int:
    return round(k * PERIOD_US)


class Peer:
    """One TCP connection to the simulator, read with our dialect's parser."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10.0)
        self.codec = make_codec(255, 190)
        self.pending: list[Any] = []

    def recv(self, timeout_s: float = 10.0) -> Any | None:
        """The next message; None after ``timeout_s``; ConnectionError at EOF."""
        deadline = time.monotonic() + timeout_s
        while not self.pending:
            left = deadline - time.monotonic()
            if left <= 0.0 or not select.select([self.sock], [], [], left)[0]:
                return None
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("the simulator closed the connection")
            self.pending += [m for m in self.codec.parse_buffer(data) or ()
                             if m.get_type() != "BAD_DATA"]
        return self.pending.pop(0)

    def expect(self, kind: str, timeout_s: float = 10.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.recv(max(0.0, deadline - time.monotonic()))
            if msg is None:
                raise TimeoutError(f"no {kind} within {timeout_s} s")
            if msg.get_type() == kind:
                return msg

    def reply(self, time_usec: int, motors: float) -> None:
        self.sock.sendall(mavlink.MAVLink_hil_actuator_controls_message(
            time_usec, [motors] * 4 + [0.0] * 12, ARMED, LOCKSTEP).pack(self.codec))

    def close(self) -> None:
        self.sock.close()


class Sim:
    """``python -m sitl serve --port 0 ARGS``; killed by the fixture whatever happens."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sitl", "serve", "--port", "0", *args],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], 30.0)
        line = self.proc.stdout.readline() if ready else ""  # type: ignore[union-attr]
        assert line.startswith("sitl serve: listening on tcp:"), line
        self.port = int(line.strip().rsplit(":", 1)[1])

    def stop(self) -> str:
        """SIGTERM; its stderr."""
        self.proc.terminate()
        _, err = self.proc.communicate(timeout=30.0)
        assert self.proc.returncode == 0, err
        return err


@pytest.fixture
def sims() -> Iterator[list[Sim]]:
    started: list[Sim] = []
    yield started
    for s in started:
        if s.proc.poll() is None:
            s.proc.kill()
        s.proc.communicate()


def fly_steps(peer: Peer, k0: int, n: int) -> int:
    """Answer ``n`` lockstep samples from ``k0`` (checked consecutive); the next k."""
    for k in range(k0, k0 + n):
        hil = peer.expect("HIL_STATE_QUATERNION")
        assert hil.time_usec == t_us(k), f"expected sample {k}, got t={hil.time_usec}"
        peer.reply(hil.time_usec, 0.6)
    return k0 + n


@pytest.mark.timeout(90)
def test_second_connection_is_refused_while_the_first_keeps_flying(sims: list[Sim]) -> None:
    sim = Sim("--lockstep", "--no-hold")
    sims.append(sim)
    first = Peer(sim.port)
    k = fly_steps(first, 0, 20)
    hijacker = Peer(sim.port)
    # It commands full throttle for the sample the first one is about to be sent.
    hijacker.reply(t_us(k), 1.0)
    texts: list[str] = []
    with pytest.raises(ConnectionError):
        while True:
            msg = hijacker.recv(20.0)
            assert msg is not None, "the refused connection was left open"
            assert msg.get_type() == "STATUSTEXT", f"the hijacker got {msg.get_type()}"
            texts.append(msg.text)
    assert texts == [REFUSED_TEXT]
    # Nothing of the hijacker's was applied: the first keeps flying, sample after sample.
    k = fly_steps(first, k, 40)
    first.close()
    err = sim.stop()
    assert "Traceback" not in err
    refused = [line for line in err.splitlines() if "refused the connection" in line]
    assert len(refused) == 1, err
    assert "1 connections, 1 refused, 0 stale commands" in err, err


@pytest.mark.timeout(90)
def test_refusals_are_logged_at_most_once_a_second(sims: list[Sim]) -> None:
    sim = Sim("--lockstep", "--no-hold")
    sims.append(sim)
    first = Peer(sim.port)
    fly_steps(first, 0, 3)
    start = time.monotonic()
    for _ in range(10):
        peer = Peer(sim.port)
        with pytest.raises(ConnectionError):
            while peer.recv(20.0) is not None:
                pass
        peer.close()
    elapsed = time.monotonic() - start
    err = sim.stop()
    refused = [line for line in err.splitlines() if "refused the connection" in line]
    assert 1 <= len(refused) <= elapsed / 1.0 + 1, err
    assert "1 connections, 10 refused" in err, err


@pytest.mark.timeout(90)
def test_takeover_replaces_the_current_connection(sims: list[Sim]) -> None:
    sim = Sim("--lockstep", "--no-hold", "--takeover")
    sims.append(sim)
    first = Peer(sim.port)
    k = fly_steps(first, 0, 10)
    newer = Peer(sim.port)
    k = fly_steps(newer, k, 10)  # sample k again, to the new connection
    with pytest.raises(ConnectionError):
        while True:
            msg = first.recv(20.0)
            assert msg is not None, "the replaced connection was left open"
    newer.close()
    err = sim.stop()
    assert "2 connections, 0 refused" in err, err


def _tilt_deg(q: Any) -> float:
    """Angle between the body z axis and the vertical (deg), from a quaternion w, x, y, z."""
    w, x, y, z = q
    return float(np.degrees(np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))))


@pytest.mark.timeout(120)
async def test_second_autopilot_is_refused_says_so_once_and_backs_off() -> None:
    client = await GcsClient(("127.0.0.1", 0)).open()
    second_gcs = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=False)
    second = None
    try:
        await stack.start()
        await client.wait_heartbeat(20.0)
        states: list[Any] = []
        client.subscribe("HIL_STATE_QUATERNION", states.append)
        result = await client.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (
            mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20000))
        assert result == mavlink.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 20.0
        while (await client.arm(True)) != mavlink.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < deadline, "arming refused"
            await asyncio.sleep(0.1)
        await client.wait_message("HIL_STATE_QUATERNION", 20.0)
        texts: list[str] = []
        second_gcs.subscribe("STATUSTEXT", lambda m: texts.append(m.text))
        second = await spawn("second autopilot", [
            "-m", "autopilot", "--sim", f"tcp:127.0.0.1:{stack.sim_port}",
            "--gcs-port", str(second_gcs.local[1]), "--gcs-local-port", "0",
            "--api-port", str(free_udp_port()), "--api-local-port", "0", "--no-log"])
        await second.first_line(r"^autopilot: system")
        second.start_draining()
        started = time.monotonic()
        deadline = started + 30.0
        while REFUSED_TEXT not in texts:
            assert time.monotonic() < deadline, f"no refusal forwarded: {second.error_text()}"
            await asyncio.sleep(0.1)
        n_before = len(states)
        await asyncio.sleep(5.0)  # some retries (every 2 s)
        elapsed = time.monotonic() - started
        assert len(states) > n_before, "the first autopilot's vehicle stopped"
        tilt = max(_tilt_deg(m.attitude_quaternion) for m in states[n_before:])
        print(f"[figure] tilt {tilt:.3f} deg, alt {states[-1].alt}", file=sys.stderr)
        assert tilt < 10.0
        await second.stop()
        lines = list(second.tail)
        assert sum("refused this autopilot" in line for line in lines) == 1, lines
        assert not any("connection closed" in line or "Traceback" in line for line in lines)
        assert texts.count(REFUSED_TEXT) == 1, texts
    finally:
        client.close()
        second_gcs.close()
        if second is not None:
            await second.stop()
        await stack.stop()
    assert stack.sim is not None
    summary = next(line for line in stack.sim.tail if "stopped at t=" in line)
    refused = int(summary.split(" refused")[0].rsplit(" ", 1)[1])
    assert " 1 connections" in summary, summary
    assert 1 <= refused <= elapsed / 2.0 + 2, summary
