"""Tests of gcs.plot on synthetic logs: panels, bounds from the log, disturbances, sources."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import matplotlib
import numpy as np
import pytest

from autopilot.quaternion import from_euler_deg
from gcs.plot import figure, log_series
from mavlink_dialect import mavlink
from mavlink_dialect.links import make_codec
from mavlink_dialect.params_wire import ParamType, encode_wire
from mavlink_dialect.tlog import TlogWriter, read_tlog

matplotlib.use("Agg")
PERIOD_US = round(1e6 / 76)
GMAX = (0.3, 0.25, 0.1)
RHO = (3.0, 2.5, 1.5)
T0_US = 2_000_000  # the log's first control step


def make_log(path: Path, *, steps: int = 760, params: bool = True, truth: bool = True,
             sim_offset_us: int = 0, release_push: bool = False) -> None:
    """10 s of a flight: roll = 20 sin(t), truth from the simulator, disturbances.

    ``sim_offset_us``: the log clock minus the simulated time (a GCS's wall clock).
    ``release_push``: also a RELEASE-timed BA_DISTURBANCE (0.5 s after the release, 0.2 s)
    sent at 0.5 s, and the simulator's release text at 6 s (a release at 6.0 s).
    """
    sim, ap, gcs = make_codec(1, 25), make_codec(1, 1), make_codec(255, 190)
    with TlogWriter(path) as w:
        if params:
            for i, (name, v) in enumerate(
                    [("ATT_KAPPA", 0.05),
                     *zip(("ATT_RHO_X", "ATT_RHO_Y", "ATT_RHO_Z"), RHO, strict=True),
                     *zip(("ATT_GMAX_X", "ATT_GMAX_Y", "ATT_GMAX_Z"), GMAX, strict=True)]):
                w.write(T0_US + sim_offset_us - 5000, mavlink.MAVLink_param_value_message(
                    name.encode(), encode_wire(v, ParamType.REAL32), ParamType.REAL32, 16,
                    i).pack(ap))
        for k in range(steps):
            sim_t = T0_US + k * PERIOD_US
            t = sim_t + sim_offset_us
            ts = k * PERIOD_US * 1e-6
            roll = 20.0 * math.sin(ts)
            q = from_euler_deg((roll, -3.0, 45.0))
            q_ahrs = from_euler_deg((roll + 1.0, -3.0, 45.0))
            rates = (math.radians(20.0) * math.cos(ts), 0.0, 0.0)
            if truth:
                w.write(t, mavlink.MAVLink_hil_state_quaternion_message(
                    sim_t, list(q), *rates, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(sim))
            w.write(t, mavlink.MAVLink_attitude_quaternion_message(
                sim_t // 1000, *q_ahrs, *rates, [0.0] * 4).pack(sim))
            w.write(t, mavlink.MAVLink_hil_actuator_controls_message(
                sim_t, [0.5, 0.6, 0.7, 0.8 * ts / 10] + [0.0] * 12, 128, 1).pack(ap))
            ref = from_euler_deg((10.0, 0.0, 45.0))
            w.write(t, mavlink.MAVLink_attitude_target_message(
                (t // 1000) % 2**32, 7, list(ref), 0, 0, 0, 0.5).pack(ap))
            status = mavlink.MAVLink_ba_controller_status_message(
                sim_t, [0.5 * math.sin(ts), 0.0, 0.0], [0.3 * math.sin(ts), 0.0, 0.0], 0, 0,
                0.05, 0.0, 0.013, 0.013, 0.013, 0.0, 0, k).pack(ap)
            w.write(t, status)
            w.write(t, status)  # logged twice (step and stream): drawn once
            if k == 76:  # t = 1 s: a BA_DISTURBANCE for t = 3 s (sim time), 0.5 s
                d = mavlink.MAVLink_ba_disturbance_message(
                    1, 0, T0_US + 3_000_000, 0.5, [0.1, 0, 0], [0, 0, 0], 0)
                w.write(t, d.pack(gcs))
                w.write(t, d.pack(ap))  # and its forwarded copy: one interval
            if k == 380:  # t = 5 s: the command form, accepted, 0.25 s
                w.write(t, mavlink.MAVLink_command_long_message(
                    1, 1, mavlink.MAV_CMD_BA_DISTURBANCE, 0, 0, 0, 0.2, 0, 0, 0,
                    0.25).pack(gcs))
                w.write(t, mavlink.MAVLink_command_ack_message(
                    mavlink.MAV_CMD_BA_DISTURBANCE, 0, 0, 0, 255, 190).pack(ap))
            if release_push and k == 38:
                w.write(t, mavlink.MAVLink_ba_disturbance_message(
                    1, 0, 500_000, 0.2, [0.1, 0, 0], [0, 0, 0], 0,
                    mavlink.BA_DISTURBANCE_TIME_BASE_RELEASE).pack(gcs))
            if release_push and k == 456:  # 6 s after the first step: the release
                w.write(t, mavlink.MAVLink_statustext_message(
                    mavlink.MAV_SEVERITY_INFO, f"sim: released at t={sim_t * 1e-6:.3f} s"
                    .encode()).pack(sim))
            if k == 608:  # t = 8 s: a BA_DISTURBANCE "now" (start_time_usec = 0), 0.1 s
                w.write(t, mavlink.MAVLink_ba_disturbance_message(
                    1, 0, 0, 0.1, [0, 0.1, 0], [0, 0, 0], 0).pack(gcs))


def spans(ax: object) -> list[tuple[float, float]]:
    out = []
    for patch in ax.patches:  # type: ignore[attr-defined]
        if hasattr(patch, "get_width"):  # Rectangle (matplotlib >= 3.9)
            x = np.array([patch.get_x(), patch.get_x() + patch.get_width()])
        else:  # Polygon
            x = np.asarray(patch.get_xy())[:, 0]
        out.append((round(float(x.min()), 3), round(float(x.max()), 3)))
    return sorted(out)


def hlines(ax: object) -> set[float]:
    ys = set()
    for line in ax.get_lines():  # type: ignore[attr-defined]
        y = np.asarray(line.get_ydata(), dtype=float)
        if len(y) == 2 and y[0] == y[1] and list(line.get_xdata()) == [0, 1]:
            ys.add(round(float(y[0]), 6))
    return ys


def test_figure_panels_bounds_and_disturbances(tmp_path: Path) -> None:
    path = tmp_path / "flight.tlog"
    make_log(path)
    series = log_series(list(read_tlog(path)))
    assert series.attitude_source.startswith("HIL_STATE_QUATERNION")
    assert len(series.t_s) == 760 and series.t_s[0] == 0.0
    fig = figure(series)
    axes = fig.axes
    assert len(axes) == 4
    ang, rate, tq, mot = axes
    assert tq.get_ylabel() == "Torque (N m)" and mot.get_ylabel() == "Command (0..1)"
    # bounds from the log's PARAM_VALUE (float32), not the paper's defaults
    f32 = [float(np.float32(v)) for v in GMAX]
    assert hlines(tq) == {round(s * g, 6) for g in f32 for s in (1, -1)}
    # each bound in view is drawn; one off scale (it would flatten the curves) is named
    peak = np.nanmax(np.abs(np.degrees(series.rates_rad_s)))
    for r in RHO:
        rho_deg = math.degrees(float(np.float32(r)))
        if rho_deg <= 1.5 * peak:
            assert round(rho_deg, 6) in hlines(rate) and round(-rho_deg, 6) in hlines(rate)
        else:
            assert round(rho_deg, 6) not in hlines(rate)
            assert f"{rho_deg:.3g}" in rate.get_title() and "off scale" in rate.get_title()
    assert "kappa" in ang.get_title()
    # the disturbances: the message and its copy merged, the command, the "now" one
    expected = [(3.0, 3.5), (5.0, 5.25), (8.0, 8.1)]
    for ax in axes:
        got = spans(ax)
        assert len(got) == 3
        assert np.asarray(got) == pytest.approx(np.asarray(expected), abs=2e-3)
    # data: truth angles, the torque once per step, the motors
    roll = ang.get_lines()[0]
    assert np.asarray(roll.get_ydata())[190] == pytest.approx(
        20 * math.sin(190 * PERIOD_US * 1e-6), abs=1e-6)
    gamma1 = np.asarray(tq.get_lines()[0].get_ydata())
    assert gamma1.max() == pytest.approx(0.3, abs=1e-3)
    assert np.asarray(mot.get_lines()[2].get_ydata()) == pytest.approx(0.7)


def test_a_disturbance_timed_from_the_release_is_drawn_after_it(tmp_path: Path) -> None:
    """time_base RELEASE: start_time_usec counts from the release text logged after it."""
    path = tmp_path / "flight.tlog"
    make_log(path, release_push=True, sim_offset_us=123_456_789)
    series = log_series(list(read_tlog(path)))
    got = [(round(a, 3), round(b, 3)) for a, b in series.disturbances]
    # 6.0 s (the release) + 0.5 s, not 0.5 s of simulated time (before the log's start)
    assert (6.5, 6.7) in got and len(got) == 4, got


def test_ahrs_source_without_truth_and_wall_clock_log(tmp_path: Path) -> None:
    path = tmp_path / "mavlink_dialect.tlog"
    make_log(path, truth=False, sim_offset_us=1_700_000_000_000_000)
    series = log_series(list(read_tlog(path)))
    assert series.attitude_source.startswith("ATTITUDE_QUATERNION")
    assert series.euler_deg[0, 0] == pytest.approx(1.0, abs=1e-5)  # the AHRS: roll + 1 deg
    # no ground truth to map simulated time: the message with a start time is off the
    # log's clock, the "now" ones are still placed
    assert (5.0, 5.25) in [(round(a, 3), round(b, 3)) for a, b in series.disturbances]


def test_wall_clock_log_maps_simulated_time(tmp_path: Path) -> None:
    path = tmp_path / "gcs-truth.tlog"
    make_log(path, sim_offset_us=1_700_000_000_000_000)
    series = log_series(list(read_tlog(path)))
    assert np.asarray(series.disturbances) == pytest.approx(
        np.asarray([(3.0, 3.5), (5.0, 5.25), (8.0, 8.1)]), abs=2e-3)


def run_plot(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gcs", "plot", *args], capture_output=True,
                          text=True, timeout=60)


def test_plot_cli_one_png_and_per_panel(tmp_path: Path) -> None:
    path = tmp_path / "flight.tlog"
    make_log(path, steps=300)
    out = tmp_path / "figs" / "flight.png"
    r = run_plot(str(path), "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = run_plot(str(path), "-o", str(out), "--per-panel")
    assert r.returncode == 0, r.stderr
    for name in ("angles", "rates", "torques", "motors"):
        png = tmp_path / "figs" / f"flight-{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert png.stat().st_size > 5000


def test_plot_cli_warnings_and_errors(tmp_path: Path) -> None:
    path = tmp_path / "noparams.tlog"
    make_log(path, steps=100, params=False)
    data = path.read_bytes()
    half = len(data) // 2
    path.write_bytes(data[:half] + b"\xfd\xfd garbage \xfe" + data[half:-7])  # damaged
    r = run_plot(str(path), "-o", str(tmp_path / "np.png"))
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert any("paper's bounds" in line for line in lines)
    assert sum("offset" in line for line in lines) == 2  # the garbage and the cut end
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    r = run_plot(str(empty), "-o", str(tmp_path / "e.png"))
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1
    codec = make_codec(1, 1)
    with TlogWriter(tmp_path / "hb.tlog") as w:
        w.write(1, mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(codec))
    r = run_plot(str(tmp_path / "hb.tlog"), "-o", str(tmp_path / "hb.png"))
    assert r.returncode == 1 and "no attitude" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = run_plot(str(tmp_path / "missing.tlog"), "-o", str(tmp_path / "m.png"))
    assert r.returncode == 1 and "cannot read" in r.stderr and "Traceback" not in r.stderr


def test_release_timed_pushes_across_releases_and_resets(tmp_path: Path) -> None:
    """Sent after a release: from that release; cleared by a reset: not drawn (reviews R1, R3)."""
    sim, ap, gcs_codec = make_codec(1, 25), make_codec(1, 1), make_codec(255, 190)
    path = tmp_path / "two-releases.tlog"

    def text(w: TlogWriter, t: int, line: str) -> None:
        w.write(t, mavlink.MAVLink_statustext_message(6, line.encode()).pack(sim))

    def push(w: TlogWriter, t: int, after_us: int, duration_s: float) -> None:
        w.write(t, mavlink.MAVLink_ba_disturbance_message(
            1, 0, after_us, duration_s, [0.1, 0, 0], [0, 0, 0], 0,
            mavlink.BA_DISTURBANCE_TIME_BASE_RELEASE).pack(gcs_codec))

    with TlogWriter(path) as w:
        for k in range(760):
            t = k * PERIOD_US
            w.write(t, mavlink.MAVLink_hil_state_quaternion_message(
                t, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(sim))
            w.write(t, mavlink.MAVLink_ba_controller_status_message(
                t, [0.0] * 3, [0.0] * 3, 0, 0, 0.05, 0.0, 0.013, 0.013, 0.013, 0.0, 0,
                k).pack(ap))
            if k == 76:  # 1 s: a release
                text(w, t, f"sim: released at t={t * 1e-6:.3f} s")
            if k == 100:  # a push for simulated time 6 s: the reset at 3 s clears it
                w.write(t, mavlink.MAVLink_ba_disturbance_message(
                    1, 0, 6_000_000, 0.5, [0.1, 0, 0], [0, 0, 0], 0,
                    mavlink.BA_DISTURBANCE_TIME_BASE_SIMULATION).pack(gcs_codec))
            if k == 152:  # 2 s: 0.5 s after that release, 0.7 s: what is left, [2.0, 2.2)
                push(w, t, 500_000, 0.7)
            if k == 228:  # 3 s: a reset, then a push waiting for the next release ...
                text(w, t, "sim: reset at t=3.000 s to roll 0.0 deg")
            if k == 240:
                push(w, t, 100_000, 0.1)
            if k == 266:  # ... cleared by a second reset before it
                text(w, t, "sim: reset at t=3.500 s to roll 0.0 deg")
            if k == 304:  # 4 s: the next release
                text(w, t, f"sim: released at t={t * 1e-6:.3f} s")
    got = [(round(a, 2), round(b, 2)) for a, b in log_series(list(read_tlog(path))).disturbances]
    assert got == [(2.0, 2.2)], got
