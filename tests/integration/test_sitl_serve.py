"""Tests of ``python -m sitl serve``: real simulator processes over TCP on 127.0.0.1.

The client is a small plain-socket MAVLink peer built on ``mavlink_dialect.links.make_codec``.
The pure parts (:mod:`sitl.hil_messages`, the hold state machine and :mod:`sitl.sim_core`) are
tested in process.
"""

from __future__ import annotations

import dataclasses
import math
import select
import signal
import socket
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from autopilot.controller import AttitudeController
from autopilot.law import BoundedLaw, Gains
from mavlink_dialect import constants, mavlink
from mavlink_dialect.links import make_codec
from mavlink_dialect.statustext import statustext_messages
from sitl.ahrs import AhrsSample
from sitl.disturbance import Disturbance, Frame
from sitl.hil_messages import (
    attitude_quaternion,
    disturbance_from_message,
    hil_state_quaternion,
    ned_to_geodetic,
    specific_force_body,
)
from sitl.scenarios import SCENARIOS
from sitl.sim_core import ActuatorCommand, ConfigError, Hold, ServeConfig, SimCore, motor_commands
from sitl.simulation import simulate

VEHICLE = load_vehicle()
PERIOD_US = 1e6 / VEHICLE.ahrs.rate_hz
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
LOCKSTEP_FLAG = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP


def t_us(k: int) -> int:
    return round(k * PERIOD_US)


def f32(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=np.float32).astype(float)


# --- the peer ----------------------------------------------------------------------------


class Peer:
    """A MAVLink peer over one TCP connection (blocking socket, our dialect's parser)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10.0)
        self.codec = make_codec(255, 190)
        self.pending: deque[Any] = deque()
        self.texts: list[Any] = []

    def recv(self, timeout: float = 10.0) -> Any | None:
        """Next message, or None after ``timeout`` s without one (STATUSTEXTs also kept)."""
        deadline = time.monotonic() + timeout
        while not self.pending:
            left = deadline - time.monotonic()
            if left <= 0.0:
                return None
            ready, _, _ = select.select([self.sock], [], [], left)
            if not ready:
                return None
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("simulator closed the connection")
            for msg in self.codec.parse_buffer(data) or ():
                if msg.get_type() != "BAD_DATA":
                    self.pending.append(msg)
        msg = self.pending.popleft()
        if msg.get_type() == "STATUSTEXT":
            self.texts.append(msg)
        return msg

    def expect(self, kind: str, timeout: float = 10.0) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            msg = self.recv(max(0.0, deadline - time.monotonic()))
            if msg is None:
                raise TimeoutError(f"no {kind} within {timeout} s")
            if msg.get_type() == kind:
                return msg

    def sample(self, timeout: float = 10.0) -> tuple[Any, Any]:
        """The next (HIL_STATE_QUATERNION, ATTITUDE_QUATERNION) pair."""
        hil = self.expect("HIL_STATE_QUATERNION", timeout)
        att = self.recv(timeout)
        assert att is not None and att.get_type() == "ATTITUDE_QUATERNION"
        assert att.time_boot_ms == hil.time_usec // 1000
        return hil, att

    def send(self, msg: Any) -> None:
        self.sock.sendall(msg.pack(self.codec))

    def reply(self, time_usec: int, motors: Any = (0.0, 0.0, 0.0, 0.0), *, armed: bool = True,
              lockstep: bool = True) -> None:
        controls = [float(u) for u in motors] + [0.0] * 12
        self.send(mavlink.MAVLink_hil_actuator_controls_message(
            time_usec, controls, ARMED if armed else 0, LOCKSTEP_FLAG if lockstep else 0))

    def text(self, contains: str, timeout: float = 10.0) -> Any:
        """The first STATUSTEXT containing ``contains`` (received before or now)."""
        deadline = time.monotonic() + timeout
        while True:
            for t in self.texts:
                if contains in t.text:
                    return t
            if self.recv(max(0.0, deadline - time.monotonic())) is None:
                raise TimeoutError(f"no STATUSTEXT with {contains!r}")

    def close(self) -> None:
        self.sock.close()


def controller() -> AttitudeController:
    return AttitudeController(BoundedLaw(Gains.paper()), VEHICLE.geometry)


def motors_for(ctrl: AttitudeController, att: Any) -> tuple[float, ...]:
    out = ctrl.step((att.q1, att.q2, att.q3, att.q4),
                    (att.rollspeed, att.pitchspeed, att.yawspeed), quat.IDENTITY,
                    VEHICLE.hover_thrust_n)
    return out.motor_commands


def angle_deg(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Rotation angle between rows of two (N, 4) quaternion arrays (deg).

    ``2 asin |vec(q_a* q_b)|``: accurate for small angles, unlike ``2 acos(q_a . q_b)``.
    """
    e = quat.error_batch(np.asarray(q_b, dtype=float), np.asarray(q_a, dtype=float))
    s = np.minimum(np.linalg.norm(e[:, 1:], axis=1), 1.0)
    return np.degrees(2.0 * np.where(e[:, 0] < 0.0, np.pi - np.arcsin(s), np.arcsin(s)))


# --- the process -------------------------------------------------------------------------


class Sim:
    """One ``sitl serve`` process; killed by the fixture whatever happens."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sitl", "serve", "--port", "0", *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], 30.0)
        line = self.proc.stdout.readline() if ready else ""  # type: ignore[union-attr]
        if not line.startswith("sitl serve: listening on tcp:"):
            self.proc.kill()
            raise RuntimeError(f"simulator did not start: {line!r} {self.proc.stderr.read()!r}")
        self.port = int(line.strip().rsplit(":", 1)[1])

    def peer(self) -> Peer:
        return Peer(self.port)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 5.0) -> tuple[int, str]:
        self.proc.send_signal(sig)
        _, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, err


@pytest.fixture
def sim() -> Iterator[Callable[..., Sim]]:
    sims: list[Sim] = []

    def start(*args: str) -> Sim:
        s = Sim(*args)
        sims.append(s)
        return s

    try:
        yield start
    finally:
        for s in sims:
            if s.proc.poll() is None:
                s.proc.kill()
            s.proc.communicate()


# --- 1. lockstep closes the loop as the in-process simulation does -----------------------


@pytest.mark.timeout(60)
def test_lockstep_equals_in_process_simulation(sim: Callable[..., Sim]) -> None:
    seed, steps = 7, 300
    s = sim("--lockstep", "--init-euler-deg", "-28,13,-23", "--seed", str(seed))
    peer = s.peer()
    ctrl = controller()
    times, q_meas = [], []
    for _ in range(steps):
        hil, att = peer.sample()
        times.append(hil.time_usec)
        q_meas.append((att.q1, att.q2, att.q3, att.q4))
        peer.reply(hil.time_usec, motors_for(ctrl, att))
    assert times == [t_us(k) for k in range(steps)]

    scenario = SCENARIOS["paper-stabilization"]
    ref = simulate(scenario, BoundedLaw(Gains.paper()), VEHICLE, seed=seed).q_meas[:steps]
    got = np.array(q_meas)
    err = angle_deg(got, ref)
    rms = float(np.sqrt(np.mean(err**2)))
    print(f"\nlockstep vs simulate: RMS {rms:.2e} deg, max {err.max():.2e} deg over {steps}")
    assert np.array_equal(got[0], ref[0])  # the first sample is bit for bit the same
    # Measured: RMS ~4e-6 deg, max ~6e-6 deg (float32 ulps of q; the brief allows 0.05 deg).
    assert rms < 1e-4 and err.max() < 1e-3
    # ... and the loop did stabilise the vehicle: it ends near level.
    assert angle_deg(got[-1:], np.array([quat.IDENTITY]))[0] < 5.0


# --- 2. lockstep stall, stale commands, reconnection -------------------------------------


@pytest.mark.timeout(60)
def test_lockstep_stall_and_reconnect(sim: Callable[..., Sim]) -> None:
    s = sim("--lockstep", "--no-hold", "--takeover")  # replacing a live connection below
    peer = s.peer()
    for k in range(10):
        hil, _ = peer.sample()
        assert hil.time_usec == t_us(k)
        peer.reply(hil.time_usec, (0.6,) * 4)
    hil, _ = peer.sample()
    assert hil.time_usec == t_us(10)
    # Stalled autopilot: nothing comes; a stale answer does not move the simulator either.
    peer.reply(t_us(9), (0.6,) * 4)
    peer.reply(t_us(10) + 1, (0.6,) * 4)
    assert peer.recv(timeout=0.5) is None
    peer.reply(t_us(10), (0.6,) * 4)
    hil, _ = peer.sample()
    assert hil.time_usec == t_us(11)
    state_11 = (hil.alt, hil.vz, list(hil.attitude_quaternion))
    # Drop the connection without answering: the next peer gets sample 11 again.
    peer.close()
    peer = s.peer()
    hil, _ = peer.sample()
    assert hil.time_usec == t_us(11)
    assert (hil.alt, hil.vz, list(hil.attitude_quaternion)) == state_11
    for k in range(11, 20):
        peer.reply(hil.time_usec, (0.6,) * 4)
        hil, _ = peer.sample()
        assert hil.time_usec == t_us(k + 1)
    # A new connection replaces the old one, which is closed.
    newer = s.peer()
    hil, _ = newer.sample()
    assert hil.time_usec == t_us(20)
    with pytest.raises(ConnectionError):
        while True:
            peer.recv(timeout=5.0)
    newer.reply(hil.time_usec, (0.6,) * 4)
    assert newer.sample()[0].time_usec == t_us(21)
    code, err = s.stop()
    assert code == 0 and "Traceback" not in err
    assert "2 stale commands" in err


# --- 3. hold until armed -----------------------------------------------------------------


@pytest.mark.timeout(60)
def test_hold_until_armed(sim: Callable[..., Sim]) -> None:
    euler, seed, held = (20.0, -10.0, 5.0), 3, 30
    s = sim("--lockstep", "--init-euler-deg", "20,-10,5", "--seed", str(seed))
    peer = s.peer()
    q0 = f32(quat.from_euler_deg(euler))
    ctrl = controller()
    samples = []
    for k in range(held):
        hil, att = peer.sample()
        assert hil.time_usec == t_us(k)
        assert np.array_equal(f32(hil.attitude_quaternion), q0)
        assert (hil.rollspeed, hil.pitchspeed, hil.yawspeed) == (0.0, 0.0, 0.0)
        assert hil.alt == 498_000 and hil.vz == 0
        samples.append((att.q1, att.q2, att.q3, att.q4, att.rollspeed))
        peer.reply(hil.time_usec, motors_for(ctrl, att), armed=False)
    assert len(set(samples)) == 1  # one AHRS sample, repeated while held
    got = []
    for _ in range(60):
        hil, att = peer.sample()
        got.append((att.q1, att.q2, att.q3, att.q4))
        peer.reply(hil.time_usec, motors_for(ctrl, att))
    text = peer.text("released")
    assert text.severity == mavlink.MAV_SEVERITY_INFO
    assert text.text == f"sim: released at t={held / 76:.3f} s"
    assert angle_deg(f32([hil.attitude_quaternion]), q0[None, :])[0] > 5.0
    # From release on the samples are those of the in-process loop, shifted by the hold.
    scenario = dataclasses.replace(SCENARIOS["paper-stabilization"], init_euler_deg=euler)
    ref = simulate(scenario, BoundedLaw(Gains.paper()), VEHICLE, seed=seed).q_meas
    assert np.array_equal(np.array(samples[0][:4]), ref[0])
    err = angle_deg(np.array(got), ref[:len(got)])
    assert err.max() < 1e-3


# --- 4. disarmed without hold: the vehicle falls and lands -------------------------------


@pytest.mark.timeout(60)
def test_disarmed_falls_to_the_ground_and_lifts_off(sim: Callable[..., Sim]) -> None:
    s = sim("--lockstep", "--no-hold", "--altitude-m", "2")
    peer = s.peer()
    alts, vzs = [], []
    for _ in range(150):
        hil, _ = peer.sample()
        alts.append(hil.alt)
        vzs.append(hil.vz)
        peer.reply(hil.time_usec, (0.8,) * 4, armed=False)
    assert alts[0] == 490_000
    assert all(b <= a for a, b in zip(alts, alts[1:], strict=False))
    text = peer.text("ground contact")
    assert text.severity == mavlink.MAV_SEVERITY_WARNING
    speed = float(text.text.split(" at ")[1].split()[0])
    assert abs(speed - math.sqrt(2.0 * 9.81 * 2.0)) < 0.5
    assert alts[-50:] == [488_000] * 50 and vzs[-50:] == [0] * 50
    # Armed at full throttle it lifts off again.
    for _ in range(40):
        peer.reply(hil.time_usec, (1.0,) * 4)
        hil, _ = peer.sample()
    assert peer.text("lift-off").severity == mavlink.MAV_SEVERITY_INFO
    assert hil.alt > 488_100 and hil.vz < 0


# --- 5. disturbances ---------------------------------------------------------------------


def disturbance(start_us: int, duration_s: float, torque: Any, frame: int = 0,
                target: int = 0) -> Any:
    return mavlink.MAVLink_ba_disturbance_message(
        target, 0, start_us, duration_s, list(torque), [0.0, 0.0, 0.0], frame)


@pytest.mark.timeout(60)
def test_disturbance_applies_from_its_start(sim: Callable[..., Sim]) -> None:
    s = sim("--lockstep", "--no-hold", "--no-noise")
    peer = s.peer()
    ctrl = controller()
    hil, att = peer.sample()
    peer.send(disturbance(510_000, 0.5, (0.0, 0.0, 0.3)))
    peer.send(disturbance(0, -1.0, (0.0, 0.0, 0.3)))
    peer.send(disturbance(0, 1.0, (0.0, math.nan, 0.0)))
    peer.send(disturbance(0, 1.0, (0.0, 0.0, 0.1), frame=7))
    peer.send(disturbance(0, 1.0, (0.0, 0.0, 0.1), target=99))  # not for us: ignored
    yaw_rates: dict[int, float] = {}
    for _ in range(60):
        yaw_rates[hil.time_usec] = hil.yawspeed
        peer.reply(hil.time_usec, motors_for(ctrl, att))
        hil, att = peer.sample()
    scheduled = peer.text("disturbance at")
    assert scheduled.severity == mavlink.MAV_SEVERITY_INFO
    assert "t=0.510 s for 0.500 s" in scheduled.text
    rejected = [t for t in peer.texts if "disturbance rejected" in t.text]
    assert [t.severity for t in rejected] == [mavlink.MAV_SEVERITY_WARNING] * 3
    assert [t.text.split(": ")[-1] for t in rejected] == [
        "duration -1 s < 0", "non-finite value", "unknown frame 7"]
    # Active from t_39 = 0.513 s (the first sample time >= 0.51 s): sample 40 shows it.
    assert all(yaw_rates[t_us(k)] == 0.0 for k in range(40))
    assert all(yaw_rates[t_us(k)] > 0.0 for k in range(40, 50))


# --- 6. real time ------------------------------------------------------------------------


def collect(peer: Peer, wall_s: float) -> list[tuple[float, int]]:
    out = []
    end = time.monotonic() + wall_s
    while (left := end - time.monotonic()) > 0.0:
        msg = peer.recv(left)
        if msg is not None and msg.get_type() == "HIL_STATE_QUATERNION":
            out.append((time.monotonic(), msg.time_usec))
    return out


@pytest.mark.timeout(60)
def test_real_time_rate_and_speed(sim: Callable[..., Sim]) -> None:
    # What holds on a busy machine: the simulated clock starts at the connection, never
    # runs ahead of the wall clock times --speed, loses no period, and at --speed 2 it gets
    # ahead of real time (impossible at 1x).  The rate and speed figures themselves are
    # benchmarks (bench/bench_loop.py --realtime).
    normal, fast = sim(), sim("--speed", "2")
    for s, speed in ((normal, 1.0), (fast, 2.0)):
        connected = time.monotonic()  # before the simulator's clock starts
        peer = s.peer()
        first = peer.sample()[0]
        assert first.time_usec == 0  # the clock starts at the connection
        rx = collect(peer, 1.5)
        assert len(rx) > 10
        ks = [round(t / PERIOD_US) for _, t in rx]
        assert ks == list(range(ks[0], ks[0] + len(ks)))
        ahead_s = [t * 1e-6 - speed * (wall - connected) for wall, t in rx]
        assert max(ahead_s) <= PERIOD_US * 1e-6 + 1e-3, max(ahead_s)
        if speed > 1.0:
            assert max(t * 1e-6 - (wall - connected) for wall, t in rx) > 0.0
    for s in (normal, fast):
        code, err = s.stop()
        assert code == 0 and "Traceback" not in err


# --- 7. command line, signals, bad peers -------------------------------------------------


@pytest.mark.timeout(60)
@pytest.mark.parametrize("args", [
    ["--speed", "0"], ["--port", "abc"], ["--vehicle", "/nonexistent"],
    ["--model", "rigid-body", "--test-stand"], ["--port", "70000"], ["--init-euler-deg", "1,2"],
    ["--system-id", "0"], ["--altitude-m", "-1"],
])
def test_bad_options_exit_2(args: list[str]) -> None:
    res = subprocess.run([sys.executable, "-m", "sitl", "serve", *args], capture_output=True,
                         text=True, timeout=30)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0]
    assert res.stdout == ""


@pytest.mark.timeout(60)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_exits_0_and_garbage_is_survived(sim: Callable[..., Sim], sig: int) -> None:
    s = sim("--no-hold")
    peer = s.peer()
    peer.sample()
    peer.sock.sendall(bytes(range(256)) * 8 + b"\xfd\x09\x00\x00" + b"\xff" * 40)
    peer.close()
    peer = s.peer()  # replaces nothing, serves as before
    peer.sample()
    peer.sock.sendall(b"\xfd\x30garbage")
    peer.sample()
    code, err = s.stop(sig, timeout=30.0)  # exits by itself (a kill would not give 0)
    assert code == 0
    assert "Traceback" not in err and "stopped at t=" in err


@pytest.mark.timeout(60)
def test_duration_stops_the_simulator(sim: Callable[..., Sim]) -> None:
    s = sim("--lockstep", "--duration", "0.5")
    peer = s.peer()
    times = []
    with pytest.raises(ConnectionError):
        while True:
            hil, _ = peer.sample()
            times.append(hil.time_usec)
            peer.reply(hil.time_usec)
    assert times == [t_us(k) for k in range(39)]  # 0 .. 38 periods = 0.5 s
    assert s.proc.wait(timeout=5) == 0


# --- pure parts, in process --------------------------------------------------------------


def test_hold_state_machine() -> None:
    hold = Hold()
    assert hold.held and hold.released_at_s is None
    assert not hold.start_period(False, 0.0)
    assert hold.start_period(True, 0.25) and not hold.held and hold.released_at_s == 0.25
    assert not hold.start_period(True, 0.5) and not hold.start_period(False, 0.5)
    assert not Hold(enabled=False).held


def test_motor_commands_esc_timeout_and_disarm() -> None:
    msg = mavlink.MAVLink_hil_actuator_controls_message(0, [0.5] * 16, ARMED, 0)
    cmd = ActuatorCommand.from_message(msg, received_s=1.0)
    assert motor_commands(cmd, 1.49) == (0.5,) * 4
    assert motor_commands(cmd, 1.5) == (0.0,) * 4
    assert motor_commands(None, 0.0) == (0.0,) * 4
    msg.mode = 0
    assert motor_commands(ActuatorCommand.from_message(msg, 1.0), 1.0) == (0.0,) * 4


def test_messages_of_a_sample() -> None:
    lat, lon = ned_to_geodetic(0.0, 0.0)
    assert (lat, lon) == (constants.HOME_LAT_DEG, constants.HOME_LON_DEG)
    lat, lon = ned_to_geodetic(1000.0, 1000.0)
    assert lat - constants.HOME_LAT_DEG == pytest.approx(math.degrees(1000.0 / 6_371_000), rel=1e-3)
    scale = math.cos(math.radians(constants.HOME_LAT_DEG))
    assert (lon - constants.HOME_LON_DEG) * scale == pytest.approx(
        math.degrees(1000.0 / 6_371_000), rel=1e-3)
    f = specific_force_body(quat.IDENTITY, 0.0, (0.0, 0.0, 0.0), mass_kg=1.0,
                            gravity_m_s2=9.80665, resting=True)
    hil = hil_state_quaternion(
        t_us=123, q=quat.IDENTITY, omega_rad_s=(0.1, 0.2, 0.3), position_m=(0.0, 0.0, 0.0),
        velocity_m_s=(3.0, 4.0, 1e6), specific_force_m_s2=f)
    assert hil.alt == 488_000 and hil.zacc == -1000 and hil.xacc == 0
    assert hil.vx == 300 and hil.vz == 32767 and hil.ind_airspeed == hil.true_airspeed == 500
    assert specific_force_body(quat.IDENTITY, 4.0, (1.0, 0.0, 0.0), mass_kg=2.0,
                               gravity_m_s2=9.81, resting=False) == (0.5, 0.0, -2.0)
    att = attitude_quaternion(5_432_100, AhrsSample((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0)))
    assert att.time_boot_ms == 5432 and att.yawspeed == 1.0
    chunks = statustext_messages(6, "x" * 80)  # MAVLink 2 chunks of 50 bytes, one id
    assert [len(c.text) for c in chunks] == [50, 30]
    assert [c.chunk_seq for c in chunks] == [0, 1] and chunks[0].id == chunks[1].id != 0


def test_disturbance_from_message() -> None:
    d = disturbance_from_message(disturbance(0, 0.25, (0.0, 0.0, 0.1), frame=1), 2.0)
    assert isinstance(d, Disturbance)
    assert (d.start_s, d.duration_s, d.torque_nm, d.frame) == (
        2.0, 0.25, (0.0, 0.0, 0.1), Frame.WORLD)
    later = disturbance_from_message(disturbance(3_000_000, 1.0, (0, 0, 0)), 5.0)
    assert isinstance(later, Disturbance) and later.start_s == 3.0
    assert disturbance_from_message(disturbance(0, math.inf, (0, 0, 0)), 0.0) == (
        "non-finite value")


def test_core_without_hold_is_the_in_process_loop() -> None:
    """SimCore fed its own samples through the controller flies simulate()'s trajectory."""
    cfg = ServeConfig(init_euler_deg=(-28.0, 13.0, -23.0), seed=11, hold=False)
    core = SimCore(VEHICLE, cfg)
    ctrl = controller()
    ref = simulate(SCENARIOS["paper-stabilization"], BoundedLaw(Gains.paper()), VEHICLE,
                   seed=11)
    for k in range(100):
        _, att = core.sample()
        assert (att.q1, att.q2, att.q3, att.q4) == tuple(ref.q_meas[k])
        np.testing.assert_array_equal(core.plant.q, ref.q[k])
        # float64 commands, as in process: bit for bit the same.
        out = ctrl.step(ref.q_meas[k].tolist(), ref.omega_meas_rad_s[k].tolist(),
                        quat.IDENTITY, VEHICLE.hover_thrust_n)
        msg = mavlink.MAVLink_hil_actuator_controls_message(
            core.plant.t_us, [*out.motor_commands] + [0.0] * 12, ARMED, 1)
        assert core.actuator(msg, lockstep=True)
        assert core.step() == []


def test_config_rejects_bad_values() -> None:
    for bad in ({"port": -1}, {"speed": 0.0}, {"system_id": 256}, {"altitude_m": math.nan},
                {"rate_range_deg_s": (1.0, 0.0, 1.0)}, {"duration_s": 0.0}):
        with pytest.raises(ConfigError):
            ServeConfig(**bad)  # type: ignore[arg-type]
