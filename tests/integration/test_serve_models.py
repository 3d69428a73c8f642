"""``sitl serve --test-stand``, ``--model rigid-body``, the barometer and the reset, as processes.

The first tests talk to a lone simulator over its TCP link with a plain-socket MAVLink peer
standing in for the autopilot; the last ones run the real stack in lockstep
(:class:`live_stack.LiveStack`) and ``python -m gcs`` against it: the reset through the
autopilot, ``gcs fly --connect`` repeating a fresh stack's flight, ``gcs watch``.
"""

from __future__ import annotations

import asyncio
import json
import math
import select
import socket
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from live_stack import LiveStack
from support import run_module

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from gcs.client import GcsClient
from mavlink_dialect import mavlink
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.fields import text_of
from mavlink_dialect.links import make_codec
from sitl.plant import Model
from sitl.sim_core import ServeConfig, SimCore

VEHICLE = load_vehicle()
PERIOD_US = 1e6 / VEHICLE.ahrs.rate_hz
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
RESET = mavlink.MAV_CMD_BA_SIM_RESET
PAPER = (-28.0, 13.0, -23.0)
WALL_CLOCK_KEYS = {"wall_time_s", "real_time_factor", "clock"}
FLIGHTS_IN_TEST = 5  # 20 measured by hand for the closing note (same check, same stack)


class Peer:
    """The autopilot's end of the HIL link: one blocking TCP socket, our dialect."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10.0)
        self.codec = make_codec(1, 1)  # as the autopilot
        self.pending: deque[Any] = deque()

    def recv(self, timeout: float = 10.0) -> Any | None:
        deadline = time.monotonic() + timeout
        while not self.pending:
            left = deadline - time.monotonic()
            if left <= 0.0 or not select.select([self.sock], [], [], left)[0]:
                return None
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("simulator closed the connection")
            self.pending.extend(m for m in self.codec.parse_buffer(data) or ()
                                if m.get_type() != "BAD_DATA")
        return self.pending.popleft()

    def period(self) -> list[Any]:
        """The messages up to and including the next ATTITUDE_QUATERNION."""
        out = []
        while True:
            msg = self.recv()
            assert msg is not None, f"no ATTITUDE_QUATERNION; got {out}"
            out.append(msg)
            if msg.get_type() == "ATTITUDE_QUATERNION":
                return out

    def reply(self, time_usec: int, motors: Any, armed: bool = True) -> None:
        self.sock.sendall(mavlink.MAVLink_hil_actuator_controls_message(
            time_usec, [*motors] + [0.0] * 12, ARMED if armed else 0, 1).pack(self.codec))

    def reset(self, *params: float) -> None:
        p = [*params] + [math.nan] * (7 - len(params))
        self.sock.sendall(mavlink.MAVLink_command_long_message(
            1, SIM_COMPONENT_ID, RESET, 0, *p).pack(self.codec))


@pytest.fixture
def serve() -> Iterator[Callable[..., Peer]]:
    """``serve(*options)``: a lockstep simulator process and a peer connected to it."""
    procs: list[subprocess.Popen[str]] = []

    def start(*args: str) -> Peer:
        proc = subprocess.Popen([sys.executable, "-m", "sitl", "serve", "--port", "0",
                                 "--lockstep", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        procs.append(proc)
        assert select.select([proc.stdout], [], [], 30.0)[0], "simulator did not start"
        line = proc.stdout.readline()  # type: ignore[union-attr]
        assert line.startswith("sitl serve: listening on tcp:"), line
        return Peer(int(line.strip().rsplit(":", 1)[1]))

    yield start
    for proc in procs:
        proc.terminate()
        try:
            proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


def kinds(msgs: list[Any]) -> list[str]:
    """The period's messages but the events: texts and the rotor speeds (NAMED_VALUE_FLOAT)."""
    return [m.get_type() for m in msgs if m.get_type() not in ("STATUSTEXT", "NAMED_VALUE_FLOAT")]


def euler_deg(att: Any) -> tuple[float, ...]:
    return tuple(math.degrees(a) for a in quat.to_euler_zyx((att.q1, att.q2, att.q3, att.q4)))


@pytest.mark.timeout(60)
def test_test_stand_process_stays_put_at_low_thrust(serve: Callable[..., Peer]) -> None:
    peer = serve("--test-stand", "--no-hold", "--altitude-m", "3", "--seed", "4")
    texts = []
    for _ in range(300):  # 3.9 s at 30 % speed: free, it would fall 3 m in under a second
        msgs = peer.period()
        texts += [text_of(m.text) for m in msgs if m.get_type() == "STATUSTEXT"]
        assert kinds(msgs) == ["HIL_SENSOR", "HIL_STATE_QUATERNION", "ATTITUDE_QUATERNION"]
        sensor, hil = msgs[-3], msgs[-2]
        assert sensor.time_usec == hil.time_usec
        assert (hil.alt, hil.vx, hil.vy, hil.vz) == (491_000, 0, 0, 0)
        assert sensor.pressure_alt == pytest.approx(491.0, abs=0.5)  # 1 Pa noise: 8 cm
        peer.reply(hil.time_usec, (0.3, 0.32, 0.3, 0.3))
    assert not [t for t in texts if "ground" in t]
    assert abs(hil.zacc) < 1000  # tilted by the roll differential, still at rest: |C(q) g|


@pytest.mark.timeout(60)
def test_rigid_body_process_is_the_core_fed_the_same_commands(
        serve: Callable[..., Peer]) -> None:
    peer = serve("--model", "rigid-body", "--no-hold", "--no-noise")
    core = SimCore(VEHICLE, ServeConfig(model=Model.RIGID_BODY, hold=False, noise=False))
    motors = (0.5, 0.6, 0.45, 0.4)
    for _ in range(40):
        hil = peer.period()[-2]
        ref = core.sample()[0]
        assert hil.time_usec == ref.time_usec and hil.alt == ref.alt == 498_000
        assert hil.attitude_quaternion == pytest.approx(ref.attitude_quaternion, abs=1e-7)
        assert hil.rollspeed == pytest.approx(ref.rollspeed, abs=1e-6)
        peer.reply(hil.time_usec, motors)
        core.actuator(mavlink.MAVLink_hil_actuator_controls_message(
            ref.time_usec, [*motors] + [0.0] * 12, ARMED, 1), lockstep=True)
        core.step()
    assert hil.rollspeed > 0.5 and hil.pitchspeed > 0.0  # rotor 2 and rotor 1 faster


@pytest.mark.timeout(60)
def test_reset_over_the_hil_link(serve: Callable[..., Peer]) -> None:
    peer = serve("--seed", "2")
    hover = (0.565,) * 4
    for _ in range(60):
        hil = peer.period()[-2]
        peer.reply(hil.time_usec, hover)
    last = peer.period()[-2]  # awaiting an answer: the reset comes instead
    peer.reset(*PAPER, 0.0, 0.0, 0.0, 20.0)
    msgs = peer.period()
    assert [m.get_type() for m in msgs][:2] == ["COMMAND_ACK", "STATUSTEXT"]
    ack, text = msgs[0], msgs[1]
    assert (ack.command, ack.result) == (RESET, mavlink.MAV_RESULT_ACCEPTED)
    assert text_of(text.text).startswith("sim: reset at t=")
    sensor, hil, att = msgs[-3:]
    assert hil.time_usec == round((round(last.time_usec / PERIOD_US) + 1) * PERIOD_US)
    assert max(abs(a - b) for a, b in zip(euler_deg(att), PAPER, strict=True)) < 0.5
    assert hil.alt == 508_000 and sensor.pressure_alt == pytest.approx(508.0, abs=0.5)
    peer.reply(last.time_usec, hover)  # answers the old sample: stale, nothing happens
    assert peer.recv(0.5) is None
    peer.reply(hil.time_usec, hover, armed=False)  # held until armed
    held = peer.period()[-1]
    assert (held.q1, held.q2, held.q3, held.q4) == (att.q1, att.q2, att.q3, att.q4)
    peer.reset(0.0, 95.0)
    ack, text = peer.recv(), peer.recv()
    assert (ack.get_type(), ack.result) == ("COMMAND_ACK", mavlink.MAV_RESULT_DENIED)
    assert text_of(text.text) == "sim: reset rejected: pitch 95 deg outside +-90 deg"


# --- the stack ------------------------------------------------------------------------


async def _station(port: int, work: Callable[[GcsClient], Any]) -> Any:
    client = await GcsClient(("127.0.0.1", port)).open()
    try:
        await client.wait_heartbeat(20.0)
        return await work(client)
    finally:
        client.close()


def station(port: int, work: Callable[[GcsClient], Any]) -> Any:
    """Run ``work(client)`` with a ground-station client listening on ``port``."""
    return asyncio.run(_station(port, work))


async def _reset_and_next_attitude(client: GcsClient) -> tuple[int, Any]:
    after: list[Any] = []
    acked = asyncio.Event()
    client.subscribe("ATTITUDE_QUATERNION", lambda m: after.append(m) if acked.is_set() else None)
    result = await client.command_long(RESET, (*PAPER, 0.0, 0.0, 0.0, 10.0), timeout_s=10.0,
                                       retries=1)
    acked.set()
    for _ in range(200):
        if after:
            break
        await asyncio.sleep(0.02)
    return result, after[0] if after else None


async def _long_offboard_loss(client: GcsClient) -> None:
    """COM_OF_LOSS_T 60 s: the ground station is not in the lockstep (as gcs fly does)."""
    from gcs.fly import _set_param

    await _set_param(client, "COM_OF_LOSS_T", 60.0)


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveStack]:
    s = LiveStack(tmp_path_factory.mktemp("serve_models_log"), lockstep=True)
    try:
        station(s.gcs_port, _long_offboard_loss)
        yield s
    finally:
        s.close()


def fly_json(*args: str) -> dict[str, Any]:
    r = run_module("gcs", "fly", "paper-stabilization", "--json", "-", *args, timeout_s=120.0)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK_KEYS}


@pytest.mark.timeout(120)
def test_reset_through_the_autopilot(stack: LiveStack) -> None:
    result, att = station(stack.gcs_port, _reset_and_next_attitude)
    assert result == mavlink.MAV_RESULT_ACCEPTED
    assert att is not None, "no ATTITUDE_QUATERNION after the reset's ACK"
    assert max(abs(a - b) for a, b in zip(euler_deg(att), PAPER, strict=True)) < 0.5
    log = stack.log()
    assert any(r.msg.get_type() == "COMMAND_LONG" and r.msg.command == RESET for r in log)
    assert any(r.msg.get_type() == "COMMAND_ACK" and r.msg.command == RESET
               and r.msg.get_srcComponent() == SIM_COMPONENT_ID for r in log)


@pytest.mark.timeout(600)
def test_gcs_fly_connect_repeats_a_fresh_stack(stack: LiveStack) -> None:
    fresh = fly_json()  # its own stack, started in the scenario's state
    assert fresh["settle_time_euler_s"] == 1.539474
    connect = ["--connect", f"udp:127.0.0.1:{stack.gcs_port}"]
    flights = [fly_json(*connect) for _ in range(FLIGHTS_IN_TEST)]
    for f in flights:
        assert f == flights[0]
    assert flights[0] == fresh


@pytest.mark.timeout(240)
def test_gcs_fly_connect_reports_the_vehicles_gains_and_clock(stack: LiveStack) -> None:
    r = run_module("gcs", "param", "set", "ATT_KAPPA", "0.06", *stack.connect)
    assert r.returncode == 0, r.stderr
    try:
        r = run_module("gcs", "fly", "paper-stabilization", "--json", "-", "--connect",
                       f"udp:127.0.0.1:{stack.gcs_port}", timeout_s=120.0)
        assert r.returncode in (0, 1), r.stderr  # 1: the file's [expect] is for kappa 0.075
        summary = json.loads(r.stdout)
        assert summary["kappa"] == pytest.approx(0.06, rel=1e-6)  # not our default 0.075
        assert summary["lockstep"] is True and summary["clock"].startswith("measured: ")
    finally:
        run_module("gcs", "param", "set", "ATT_KAPPA", "0.075", *stack.connect)
    try:  # given gains are set by PARAM_SET (gcs.flight_setup.set_vehicle_gains) and stay
        r = run_module("gcs", "fly", "paper-stabilization", "--kappa", "0.05", "--json", "-",
                       "--connect", f"udp:127.0.0.1:{stack.gcs_port}", timeout_s=120.0)
        assert r.returncode in (0, 1), r.stderr
        assert json.loads(r.stdout)["kappa"] == pytest.approx(0.05, rel=1e-6)
        r = run_module("gcs", "param", "get", "ATT_KAPPA", *stack.connect)
        assert "0.05" in r.stdout, r.stdout
    finally:
        run_module("gcs", "param", "set", "ATT_KAPPA", "0.075", *stack.connect)


@pytest.mark.timeout(120)
def test_gcs_fly_connect_refuses_what_a_reset_refuses(stack: LiveStack) -> None:
    r = run_module("gcs", "fly", "paper-stabilization", "--altitude-m", "20000", "--connect",
                   f"udp:127.0.0.1:{stack.gcs_port}", timeout_s=60.0)
    assert r.returncode != 0
    assert "refused the reset" in r.stderr and "height 20000 m" in r.stderr, r.stderr


@pytest.mark.timeout(120)
async def _reset_to_start(client: GcsClient) -> int:
    """The serve defaults as a reset: level, at rest, 10 m (whatever flew before)."""
    return await client.command_long(RESET, (0.0,) * 6 + (10.0,), timeout_s=10.0, retries=1)


def test_gcs_watch_shows_height_climb_mode_and_landed_state(stack: LiveStack) -> None:
    assert station(stack.gcs_port, _reset_to_start) == mavlink.MAV_RESULT_ACCEPTED
    r = run_module("gcs", "watch", "--once", *stack.connect, timeout_s=60.0)
    assert r.returncode == 0, r.stderr
    for needle in ("height (m)", "climb (m/s)", "landed", "mode STABILIZED"):
        assert needle in r.stdout, r.stdout
    lines = r.stdout.splitlines()
    row = lines[[i for i, line in enumerate(lines) if "height (m)" in line][0] + 2]
    height, climb, amsl, *_ = row.strip("│┃| ").split()[0::2] if "│" in row else row.split()
    assert float(height) == pytest.approx(10.0, abs=1.0), row  # held at 10 m after the reset
    assert abs(float(climb)) < 1.0 and float(amsl) == pytest.approx(498.0, abs=1.0), row
    assert "on ground" in row or "in air" in row, row


def test_watch_state_takes_height_from_altitude_before_vfr_hud() -> None:
    from rich.console import Console

    from gcs.watch import WatchState, render

    state = WatchState()
    state.update(mavlink.MAVLink_vfr_hud_message(0.0, 0.0, 90, 47, 503.25, -0.75))
    assert (state.height_m, state.climb_m_s, state.throttle_pct) == (15.25, -0.75, 47)
    state.update(mavlink.MAVLink_altitude_message(0, 0.0, 502.5, 14.5, 14.5, math.nan, math.nan))
    state.update(mavlink.MAVLink_vfr_hud_message(0.0, 0.0, 90, 47, 503.25, 1.5))
    assert (state.height_m, state.climb_m_s, state.altitude_amsl_m) == (14.5, 1.5, 502.5)
    state.update(mavlink.MAVLink_extended_sys_state_message(
        mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_LANDING))
    console = Console(width=120, record=True, file=open("/dev/null", "w"))  # noqa: SIM115
    console.print(render(state))
    text = console.export_text()
    for needle in ("14.50", "+1.50", "502.5", "47", "landing"):
        assert needle in text, needle
