"""Tests of gcs.replay: the check-replay comparison on synthetic logs, and replay's pacing."""

from __future__ import annotations

import asyncio
import math
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot.controller import AttitudeController
from autopilot.law import BoundedLaw, Gains
from autopilot.quaternion import from_euler_deg
from gcs.replay import (
    ReplayError,
    batches,
    check_records,
    check_steps,
    control_steps,
)
from mavlink_dialect import mavlink
from mavlink_dialect.links import make_codec
from mavlink_dialect.params_wire import ParamType, encode_wire
from mavlink_dialect.tlog import TlogWriter, read_tlog
from sitl.processes import free_udp_port
from sitl.stack import Stack

VEHICLE = load_vehicle()
GEO = VEHICLE.geometry
MAX_THRUST_N = GEO.max_thrust_n
PERIOD_US = round(1e6 / 76)


def f32(values):
    return [float(np.float32(v)) for v in values]


def param_frames(codec, gains: Gains, sign_sel: int) -> list[bytes]:
    values = {"ATT_KAPPA": gains.kappa,
              **{f"ATT_RHO_{a}": gains.rho_rad_s[i] for i, a in enumerate("XYZ")},
              **{f"ATT_GMAX_{a}": gains.gamma_max_nm[i] for i, a in enumerate("XYZ")}}
    frames = [mavlink.MAVLink_param_value_message(
        name.encode(), encode_wire(v, ParamType.REAL32), ParamType.REAL32, 16, i).pack(codec)
        for i, (name, v) in enumerate(values.items())]
    frames.append(mavlink.MAVLink_param_value_message(
        b"ATT_SIGN_SEL", encode_wire(sign_sel, ParamType.INT32), ParamType.INT32, 16,
        7).pack(codec))
    frames.append(mavlink.MAVLink_param_value_message(  # not a law parameter: ignored
        b"MPC_THR_HOVER", 0.4, ParamType.REAL32, 16, 9).pack(codec))
    return frames


def synthetic_log(path: Path, *, steps: int = 120, change_at: int | None = None,
                  tamper: dict[int, float] | None = None, disarmed: range = range(0),
                  noise_frames: bool = True) -> None:
    """A log as the autopilot writes it, with the law computed here (float32 on the wire)."""
    sim = make_codec(1, 25)
    ap = make_codec(1, 1)
    gcs = make_codec(255, 190)
    rng = np.random.default_rng(3)
    gains = [Gains.paper(), Gains(kappa=0.05, rho_rad_s=(2.0, 2.0, 1.0),
                                  gamma_max_nm=(0.3, 0.3, 0.12))]
    sign = [1, 0]
    active = 0
    ctrl = AttitudeController(BoundedLaw(gains[0], sign_selection=True), GEO)
    with TlogWriter(path) as w:
        for f in param_frames(ap, gains[0], sign[0]):
            w.write(0, f)
        for k in range(steps):
            t = 1_000_000 + k * PERIOD_US
            if change_at is not None and k == change_at:
                active = 1
                for f in param_frames(ap, gains[1], sign[1]):
                    w.write(t - 1, f)
                ctrl = AttitudeController(BoundedLaw(gains[1], sign_selection=False), GEO)
            euler = (40 * math.sin(0.05 * k), -25 * math.cos(0.03 * k), 170 * math.sin(0.01 * k))
            q = f32(from_euler_deg(euler))
            omega = f32(rng.normal(0.0, 2.0, 3))
            q_ref = f32(from_euler_deg((5.0, -3.0, 9.0 * math.sin(0.02 * k))))
            thrust = f32([0.35 + 0.1 * math.sin(0.1 * k)])[0]
            out = ctrl.step(q, omega, q_ref, thrust * MAX_THRUST_N)
            armed = k not in disarmed
            commands = list(out.motor_commands) if armed else [0.0] * 4
            if tamper and k in tamper:
                commands[2] += tamper[k]
            w.write(t, mavlink.MAVLink_attitude_quaternion_message(
                t // 1000, *q, *omega, [0.0] * 4).pack(sim))
            if noise_frames:  # a GCS setpoint and an autopilot stream in between
                w.write(t, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(gcs))
                w.write(t, mavlink.MAVLink_attitude_quaternion_message(
                    t // 1000, *q, *omega, [0.0] * 4).pack(ap))
            w.write(t, mavlink.MAVLink_hil_actuator_controls_message(
                t, [*commands, *[0.0] * 12], 128 if armed else 0, 1).pack(ap))
            w.write(t, mavlink.MAVLink_attitude_target_message(
                t // 1000, 7, q_ref, 0.0, 0.0, 0.0, thrust).pack(ap))
            w.write(t, mavlink.MAVLink_ba_controller_status_message(
                t, list(out.law.demand_nm), list(out.law.gamma_nm), 0, 0,
                gains[active].kappa, 0.0, 0.013, 0.013, 0.013, 0.0, 0, k).pack(ap))
        # a last sample without its outputs (the log was cut)
        w.write(t + PERIOD_US, mavlink.MAVLink_attitude_quaternion_message(
            0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 4).pack(sim))


def test_exact_log_passes(tmp_path: Path) -> None:
    path = tmp_path / "exact.tlog"
    synthetic_log(path)
    result = check_records(read_tlog(path), VEHICLE)
    assert result.steps == 120
    assert result.armed_steps == 120
    assert result.incomplete == 1
    assert result.param_sets == 1
    assert result.max_deviation <= 1.2e-7  # at most one float32 ulp of values < 1
    assert set(result.by_quantity) == {"motor command", "gamma_nm", "gamma_unsat_nm"}


def test_tampered_command_is_found(tmp_path: Path) -> None:
    path = tmp_path / "bad.tlog"
    synthetic_log(path, tamper={57: 3e-5})
    result = check_records(read_tlog(path), VEHICLE)
    w = result.worst
    assert w is not None
    assert w.quantity == "motor command" and w.index == 2 and w.step == 57
    assert w.value == pytest.approx(3e-5, rel=0.02)


def test_parameter_change_is_followed(tmp_path: Path) -> None:
    path = tmp_path / "change.tlog"
    synthetic_log(path, change_at=60)
    result = check_records(read_tlog(path), VEHICLE)
    assert result.param_sets == 2
    assert result.max_deviation <= 1.2e-7
    # the same steps checked with the first parameters only do not pass
    steps = list(control_steps(read_tlog(path)))
    frozen = [s.__class__(**{**{f: getattr(s, f) for f in s.__dataclass_fields__},
                             "params": steps[0].params}) for s in steps]
    assert check_steps(frozen, VEHICLE).max_deviation > 1e-3


def test_disarmed_steps_expect_zero_commands(tmp_path: Path) -> None:
    path = tmp_path / "disarmed.tlog"
    synthetic_log(path, disarmed=range(0, 30))
    result = check_records(read_tlog(path), VEHICLE)
    assert result.armed_steps == 90
    assert result.max_deviation <= 1.2e-7
    # logged non-zero commands while disarmed are a deviation
    path2 = tmp_path / "disarmed-bad.tlog"
    synthetic_log(path2, disarmed=range(0, 30), tamper={10: 0.25})
    assert check_records(read_tlog(path2), VEHICLE).max_deviation == pytest.approx(0.25)


def test_missing_parameters_are_an_error(tmp_path: Path) -> None:
    path = tmp_path / "noparams.tlog"
    synthetic_log(path, steps=5)
    records = [r for r in read_tlog(path) if r.msg.get_type() != "PARAM_VALUE"]
    with pytest.raises(ReplayError, match="ATT_KAPPA"):
        check_records(records, VEHICLE)


def test_check_replay_cli(tmp_path: Path) -> None:
    good, bad = tmp_path / "good.tlog", tmp_path / "bad.tlog"
    synthetic_log(good, steps=40)
    synthetic_log(bad, steps=40, tamper={20: 1e-3})

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "gcs", "check-replay", *args],
                              capture_output=True, text=True, timeout=60)

    r = run(str(good))
    assert r.returncode == 0, r.stderr
    assert "PASS" in r.stdout and "40 control steps" in r.stdout
    r = run(str(bad))
    assert r.returncode == 1
    assert "FAIL" in r.stdout and "motor command[2] at step 20" in r.stdout
    assert run(str(bad), "--tolerance", "0.01").returncode == 0
    r = run(str(tmp_path / "missing.tlog"))
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    r = run(str(empty))
    assert r.returncode == 1 and "no complete control step" in r.stderr


def test_batches_join_frames_of_one_instant(tmp_path: Path) -> None:
    path = tmp_path / "b.tlog"
    synthetic_log(path, steps=3, noise_frames=False)
    records = list(read_tlog(path))
    out = list(batches(records))
    assert b"".join(d for _, d in out) == b"".join(r.raw for r in records)
    assert all(len(d) <= 1400 for _, d in out)
    # 3 steps of 4 frames at one time each, the params at t=0, the cut sample
    assert [t for t, _ in out] == [0, 1_000_000, 1_000_000 + PERIOD_US,
                                   1_000_000 + 2 * PERIOD_US, 1_000_000 + 3 * PERIOD_US]


def test_replay_timing_and_content(tmp_path: Path) -> None:
    """Frames arrive unchanged, with the recorded spacing divided by --speed."""
    path = tmp_path / "timed.tlog"
    codec = make_codec(1, 1)
    frames = [mavlink.MAVLink_system_time_message(k, k).pack(codec) for k in range(5)]
    with TlogWriter(path) as w:
        for k, f in enumerate(frames):
            w.write(5_000_000 + k * 400_000, f)  # 0.4 s apart: 1.6 s of log
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10.0)
    port = sock.getsockname()[1]
    launched = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "replay", str(path), "--to",
                             f"udp:127.0.0.1:{port}", "--speed", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        got, times = [], []
        for _ in frames:
            data = sock.recv(2048)
            got.append(data)
            times.append(time.monotonic())
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
        sock.close()
    assert proc.returncode == 0, err
    assert got == frames
    # 0.4 s / speed 2: frame k is never sent before 0.2 k s after the start (a busy machine
    # can only delay it), and the whole log takes less than its recorded 1.6 s.
    since_launch = np.array(times) - launched
    assert np.all(since_launch >= 0.2 * np.arange(len(frames)) - 0.005), since_launch
    assert times[-1] - times[0] < 1.6, np.diff(times)
    assert "replayed 5 frames" in out


def test_replay_reads_past_damage(tmp_path: Path) -> None:
    """A damaged log is replayed up to and past the damage, with a warning."""
    path = tmp_path / "damaged.tlog"
    codec = make_codec(1, 1)
    frames = [mavlink.MAVLink_system_time_message(k, k).pack(codec) for k in range(6)]
    with TlogWriter(path) as w:
        for k, f in enumerate(frames):
            w.write(k * 1000, f)
    data = path.read_bytes()
    cut = sum(8 + len(f) for f in frames[:3])
    path.write_bytes(data[:cut] + b"\x00garbage\xfd\x01" + data[cut:] + struct.pack(">Q", 9))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10.0)
    try:
        r = subprocess.run([sys.executable, "-m", "gcs", "replay", str(path), "--to",
                            f"udp:127.0.0.1:{sock.getsockname()[1]}", "--speed", "10"],
                           capture_output=True, text=True, timeout=60)
        received = b""
        while len(received) < sum(len(f) for f in frames):
            received += sock.recv(4096)
    finally:
        sock.close()
    assert r.returncode == 0, r.stderr
    assert received == b"".join(frames)
    warnings = r.stderr.strip().splitlines()
    assert len(warnings) == 2 and all(w.startswith("warning: offset ") for w in warnings)


def test_replay_bad_arguments(tmp_path: Path) -> None:
    for args in (["--speed", "0"], ["--speed", "x"], ["--to", "tcp:127.0.0.1:5"]):
        r = subprocess.run([sys.executable, "-m", "gcs", "replay", str(tmp_path / "x.tlog"),
                            *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr



# ----------------------------------------------------------------------------- a real flight
async def _gcs_async(*args: str) -> tuple[int, str, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs", *args, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE)
    try:
        out, err = await asyncio.wait_for(proc.communicate(), 40.0)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        raise
    return proc.returncode or 0, out.decode(), err.decode()


async def _lockstep_flight(log_dir: Path) -> list[tuple[list[str], int, str]]:
    """Arm, fly an attitude in OFFBOARD, change a gain, disturb, disarm: in lockstep."""
    port = free_udp_port()
    link = ["--connect", f"udp:127.0.0.1:{port}", "--timeout", "15"]
    steps = [
        # lockstep runs tens of times faster than the wall clock: a longer loss timeout
        ["param", "set", "COM_OF_LOSS_T", "30"],
        ["arm"],
        ["attitude", "--roll", "15", "--yaw", "-20", "--duration", "1.5", "--offboard"],
        ["param", "set", "ATT_KAPPA", "0.06"],
        ["disturb", "--torque", "0.05,0,0", "--duration", "0.25", "--via", "command"],
        ["track", "--axis", "yaw", "--offset", "9", "--amplitude", "9", "--period", "30",
         "--duration", "1", "--offboard"],
        ["disarm", "--force"],
    ]
    done = []
    async with Stack(gcs_port=port, lockstep=True, log_dir=str(log_dir)):
        for args in steps:
            code, out, err = await _gcs_async(*args, *link)
            done.append((args, code, out + err))
            if code != 0:
                break
    return done


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    log_dir = tmp_path_factory.mktemp("lockstep")
    done = asyncio.run(_lockstep_flight(log_dir))
    for args, code, text in done:
        assert code == 0, (args, text)
    logs = sorted(log_dir.glob("*.tlog"))
    assert len(logs) == 1
    return logs[0]


def test_check_replay_passes_on_a_lockstep_flight(flight_log: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "gcs", "check-replay", str(flight_log)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "PASS" in r.stdout
    result = check_records(read_tlog(flight_log), VEHICLE)
    assert result.param_sets >= 2  # the kappa change mid-flight
    assert result.armed_steps > 76 * 3  # > 3 s flown armed
    assert result.max_deviation <= 1.2e-7
    # the flight did happen: the reference was followed while armed
    steps = list(control_steps(read_tlog(flight_log)))
    assert max(abs(s.gamma_nm[0]) for s in steps if s.armed) > 0.01


def test_check_replay_fails_on_a_changed_command(flight_log: Path, tmp_path: Path) -> None:
    """One motor command changed by 1e-4 (and re-signed with a valid CRC) is found."""
    records = list(read_tlog(flight_log))
    codec = make_codec(1, 1)
    armed = [i for i, r in enumerate(records) if r.msg.get_type() == "HIL_ACTUATOR_CONTROLS"
             and r.msg.mode & 128]
    k = armed[len(armed) // 2]
    msg = records[k].msg
    controls = list(msg.controls)
    controls[1] += 1e-4
    changed = mavlink.MAVLink_hil_actuator_controls_message(
        msg.time_usec, controls, msg.mode, msg.flags)
    out = tmp_path / "changed.tlog"
    with TlogWriter(out) as w:
        for i, r in enumerate(records):
            w.write(r.t_us, changed.pack(codec) if i == k else r.raw)
    r = subprocess.run([sys.executable, "-m", "gcs", "check-replay", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1, r.stdout
    assert "FAIL" in r.stdout and "motor command[1]" in r.stdout
    assert f"logged {float(np.float32(controls[1]))!r}" in r.stdout


def test_damaged_flight_log_is_read_past_the_damage(flight_log: Path, tmp_path: Path) -> None:
    data = flight_log.read_bytes()
    middle = len(data) // 2
    damaged = tmp_path / "damaged.tlog"
    damaged.write_bytes(data[:middle] + b"\xfe\x05garbage-in-the-middle\xfd" * 4
                        + data[middle:len(data) - 11])
    warnings: list[str] = []
    records = list(read_tlog(damaged, on_warning=warnings.append))
    full = list(read_tlog(flight_log))
    assert len(warnings) == 2
    assert f"offset {middle}" in warnings[0] or f"offset {middle - 1}" in warnings[0] \
        or "offset" in warnings[0]
    assert "truncated" in warnings[1]
    # everything but the record the garbage cut into and the last one
    assert len(full) - 3 <= len(records) <= len(full) - 1
    assert records[-1].t_us >= full[-2].t_us - 100_000
    r = subprocess.run([sys.executable, "-m", "gcs", "check-replay", str(damaged)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert r.stderr.count("warning: offset") == 2 and "Traceback" not in r.stderr


def test_plot_of_the_flight_log(flight_log: Path, tmp_path: Path) -> None:
    from gcs.plot import figure, log_series

    series = log_series(list(read_tlog(flight_log)))
    assert series.bounds_from_log
    assert series.gamma_max_nm == pytest.approx((0.4, 0.4, 0.15), rel=1e-6)
    assert series.attitude_source.startswith("HIL_STATE_QUATERNION")
    assert len(series.disturbances) == 1
    fig = figure(series)
    assert len(fig.axes) == 4
    assert np.nanmax(np.abs(series.euler_deg[:, 0])) > 10  # the 15 deg roll was flown
    out = tmp_path / "flight.png"
    r = subprocess.run([sys.executable, "-m", "gcs", "plot", str(flight_log), "-o", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 20_000
