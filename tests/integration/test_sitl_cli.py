"""``python -m sitl simulate``: JSON summary, files, plot and option errors (exit code 2)."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from airframe.vehicle import DEFAULT_VEHICLE_FILE, load_vehicle
from autopilot import quaternion as quat
from autopilot.law import BoundedLaw, Gains
from sitl.figures import plot_trajectory
from sitl.metrics import summarize
from sitl.scenarios import SCENARIOS
from sitl.simulation import Model, simulate

REPO = Path(__file__).resolve().parents[2]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SUMMARY_KEYS = {"settle_time_s", "settle_time_euler_s", "final_error_deg", "max_abs_torque_nm",
                "max_abs_rate_rad_s", "torque_bound_violations", "sim_time_s", "wall_time_s",
                "real_time_factor"}


def sitl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sitl", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


def simulate_json(*args: str) -> dict:
    proc = sitl("simulate", *args)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_json_on_stdout() -> None:
    out = simulate_json("paper-stabilization", "--duration", "2", "--no-noise")
    assert SUMMARY_KEYS <= set(out)
    assert len(out["max_abs_torque_nm"]) == 3 and len(out["max_abs_rate_rad_s"]) == 3
    assert all(isinstance(x, float) for x in out["max_abs_torque_nm"])
    assert out["scenario"] == "paper-stabilization"
    assert out["model"] == "quadrotor"  # the default
    assert out["sim_time_s"] == pytest.approx(2.0, abs=1.0 / 76.0)
    assert out["torque_bound_violations"] == 0
    assert out["settle_time_euler_s"] == pytest.approx(1.54, abs=0.3)
    assert out["wall_time_s"] > 0.0
    assert out["real_time_factor"] == pytest.approx(out["sim_time_s"] / out["wall_time_s"])
    for key in ("kappa", "rho_rad_s", "gamma_max_nm"):
        assert key in out
    assert out["kappa"] == 0.075


def test_json_to_file(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    proc = sitl("simulate", "paper-stabilization", "--duration", "0.5", "--json", str(path))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    data = json.loads(path.read_text(encoding="utf-8"))
    assert SUMMARY_KEYS <= set(data)
    assert data["sim_time_s"] == pytest.approx(0.5, abs=1.0 / 76.0)


def test_plot_writes_png(tmp_path: Path) -> None:
    png = tmp_path / "run.png"
    proc = sitl("simulate", "paper-stabilization", "--duration", "1", "--plot", str(png))
    assert proc.returncode == 0, proc.stderr
    json.loads(proc.stdout)
    data = png.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 10_000


@pytest.mark.parametrize("model", [Model.RIGID_BODY, Model.QUADROTOR])
def test_plot_trajectory_figure(tmp_path: Path, model: Model) -> None:
    gains = Gains.paper()
    scenario = dataclasses.replace(SCENARIOS["paper-disturbance"], duration_s=6.0)
    traj = simulate(scenario, BoundedLaw(gains), load_vehicle(), model=model, noise=False)
    png = tmp_path / "fig.png"
    fig = plot_trajectory(traj, png)
    try:
        assert png.read_bytes()[:8] == PNG_SIGNATURE
        axes = fig.get_axes()
        assert len(axes) >= 3
        labels = [ax.get_ylabel() for ax in axes]
        assert "Angle (deg)" in labels[0] and "Rate" in labels[1] and "Torque" in labels[2]
        assert axes[-1].get_xlabel() == "Time (s)"
        if model is Model.QUADROTOR:
            assert len(axes) == 4  # motor commands panel
        torque_ax = axes[2]
        horizontal = set()
        for line in torque_ax.lines:
            y = np.asarray(line.get_ydata(), dtype=float)
            if y.size == 2 and y[0] == y[1]:
                horizontal.add(round(float(y[0]), 12))
        peak_nm = np.abs(traj.gamma_nm).max()
        for g in gains.gamma_max_nm:  # drawn when in view, named in the title when not
            if g <= 1.5 * peak_nm:
                assert round(g, 12) in horizontal and round(-g, 12) in horizontal
            else:
                assert f"{g:.3g}" in torque_ax.get_title()
        rate_ax = axes[1]
        rate_lines = {round(float(np.asarray(ln.get_ydata())[0]), 9) for ln in rate_ax.lines
                      if np.asarray(ln.get_ydata()).size == 2}
        peak = np.abs(np.degrees(traj.omega_rad_s)).max()
        for r in gains.rho_rad_s:  # drawn when in view, named in the title when not
            if math.degrees(r) <= 1.5 * peak:
                assert round(math.degrees(r), 9) in rate_lines
            else:
                assert f"{math.degrees(r):.3g}" in rate_ax.get_title()
        assert f"kappa {gains.kappa:.4g}" in axes[0].get_title()
        settle = summarize(traj)["settle_time_euler_s"]  # marked when there is one
        assert ("settled" in axes[0].get_title()) == (settle is not None)
        # the torque curves are the law's commands
        data_lines = [ln for ln in torque_ax.lines if np.asarray(ln.get_ydata()).size > 2]
        np.testing.assert_array_equal(data_lines[0].get_ydata(), traj.gamma_nm[:, 0])
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["paper-stabilization", "--kappa", "0.5"], "Theorem 1"),
        (["paper-stabilization", "--rho", "1,2"], "--rho"),
        (["no-such-scenario"], "invalid choice"),
        (["paper-stabilization", "--duration", "-1"], "--duration"),
        (["paper-stabilization", "--duration", "0"], "--duration"),
        (["paper-stabilization", "--init-euler-deg", "a,b,c"], "--init-euler-deg"),
        (["paper-stabilization", "--vehicle", "/nonexistent/vehicle.toml"], "nonexistent"),
        (["paper-stabilization", "--model", "helicopter"], "--model"),
        (["paper-stabilization", "--gamma-max", "0.1,0.1,0.1"], "Theorem 1"),
        (["paper-stabilization", "--rho", "1,0,1"], "rho"),
        (["paper-stabilization", "--kappa", "nan"], "--kappa"),
        (["paper-stabilization", "--law", "pid"], "--law"),
    ],
)
def test_bad_options_exit_2_with_one_line(args: list[str], needle: str) -> None:
    proc = sitl("simulate", *args)
    assert proc.returncode == 2
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0]
    assert proc.stdout == ""


def test_bad_vehicle_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[body]\nmass_kg = 1.0\n", encoding="utf-8")
    proc = sitl("simulate", "paper-stabilization", "--vehicle", str(bad))
    assert proc.returncode == 2
    assert len(proc.stderr.splitlines()) == 1


def test_missing_subcommand_exit_2() -> None:
    proc = sitl()
    assert proc.returncode == 2
    assert len(proc.stderr.splitlines()) == 1


def test_help_lists_the_options() -> None:
    proc = sitl("simulate", "--help")
    assert proc.returncode == 0
    for opt in ("--model", "--law", "--no-sign-selection", "--init-euler-deg",
                "--init-rates-deg-s", "--duration", "--seed", "--no-noise", "--kappa", "--rho",
                "--gamma-max", "--vehicle", "--json", "--plot"):
        assert opt in proc.stdout


def test_option_model_rigid_body() -> None:
    rb = simulate_json("paper-stabilization", "--model", "rigid-body", "--duration", "3")
    quad = simulate_json("paper-stabilization", "--model", "quadrotor", "--duration", "3")
    assert rb["model"] == "rigid-body" and quad["model"] == "quadrotor"
    assert rb["max_abs_applied_torque_nm"] == rb["max_abs_torque_nm"]
    assert rb["settle_time_euler_s"] == pytest.approx(1.55, abs=0.3)


def initial_error_deg(euler_deg: list[float]) -> float:
    q = quat.from_euler_zyx(*np.radians(euler_deg))
    return math.degrees(2.0 * math.acos(abs(q[0])))


def test_option_init_euler_deg() -> None:
    out = simulate_json("paper-stabilization", "--init-euler-deg", "10,20,30", "--duration",
                        "0.1", "--no-noise")
    assert out["max_error_deg"] == pytest.approx(initial_error_deg([10, 20, 30]), abs=0.01)
    neg = simulate_json("paper-stabilization", "--init-euler-deg=-10,-20,-30", "--duration",
                        "0.1", "--no-noise")
    assert neg["max_error_deg"] == pytest.approx(initial_error_deg([-10, -20, -30]), abs=0.01)


def test_option_init_euler_deg_negative_first_value_with_space() -> None:
    # The paper's own initial condition (section 5.1) starts with a negative roll; the option
    # as documented in the help (``--init-euler-deg R,P,Y``) must accept it.
    out = simulate_json("paper-stabilization", "--init-euler-deg", "-28,13,-23", "--duration",
                        "0.1", "--no-noise")
    assert out["max_error_deg"] == pytest.approx(initial_error_deg([-28, 13, -23]), abs=0.01)


def test_option_init_rates_negative_first_value_with_space() -> None:
    # As above for ``--init-rates-deg-s P,Q,R`` (the slew-limit scenario starts at -216 deg/s).
    out = simulate_json("paper-stabilization", "--init-rates-deg-s", "-100,50,20",
                        "--duration", "0.05", "--no-noise", "--model", "rigid-body")
    assert out["max_abs_rate_rad_s"][0] == pytest.approx(math.radians(100.0), rel=0.05)


def test_option_init_rates_deg_s() -> None:
    out = simulate_json("paper-stabilization", "--init-rates-deg-s", "100,50,20", "--duration",
                        "0.05", "--no-noise", "--model", "rigid-body")
    assert out["max_abs_rate_rad_s"][0] == pytest.approx(math.radians(100.0), rel=0.05)
    assert out["max_abs_rate_rad_s"][1] == pytest.approx(math.radians(50.0), rel=0.05)
    neg = simulate_json("paper-stabilization", "--init-rates-deg-s=-100,50,20", "--duration",
                        "0.05", "--no-noise", "--model", "rigid-body")
    assert neg["max_abs_rate_rad_s"][0] == pytest.approx(math.radians(100.0), rel=0.05)


def test_option_duration() -> None:
    out = simulate_json("paper-tracking", "--duration", "1.5")
    assert out["sim_time_s"] == pytest.approx(1.5, abs=1.0 / 76.0)
    assert out["samples"] == round(1.5 * 76) + 1


def test_option_seed_and_no_noise() -> None:
    a = simulate_json("paper-stabilization", "--duration", "1", "--seed", "1")
    b = simulate_json("paper-stabilization", "--duration", "1", "--seed", "2")
    a2 = simulate_json("paper-stabilization", "--duration", "1", "--seed", "1")
    assert a["seed"] == 1 and b["seed"] == 2 and a["noise"] is True
    assert a["final_error_deg"] == a2["final_error_deg"]
    assert a["final_error_deg"] != b["final_error_deg"]
    c = simulate_json("paper-stabilization", "--duration", "1", "--seed", "1", "--no-noise")
    d = simulate_json("paper-stabilization", "--duration", "1", "--seed", "2", "--no-noise")
    assert c["noise"] is False and c["final_error_deg"] == d["final_error_deg"]


def test_option_gains() -> None:
    out = simulate_json("paper-stabilization", "--duration", "0.5", "--kappa", "0.05",
                        "--rho", "3,3,1.5", "--gamma-max", "0.3,0.3,0.12")
    assert out["kappa"] == 0.05
    assert out["rho_rad_s"] == [3.0, 3.0, 1.5]
    assert out["gamma_max_nm"] == [0.3, 0.3, 0.12]
    assert all(t <= g for t, g in zip(out["max_abs_torque_nm"], out["gamma_max_nm"],
                                      strict=True))


def test_option_law_unbounded() -> None:
    out = simulate_json("paper-disturbance", "--law", "unbounded", "--no-noise")
    assert out["law"] == "UnboundedLaw"
    assert out["torque_bound_violations"] > 0
    bounded = simulate_json("paper-disturbance", "--law", "bounded", "--no-noise")
    assert bounded["law"] == "BoundedLaw" and bounded["torque_bound_violations"] == 0


def test_option_no_sign_selection() -> None:
    out = simulate_json("paper-stabilization", "--no-sign-selection", "--duration", "0.5",
                        "--init-euler-deg", "0,0,200", "--no-noise", "--model", "rigid-body")
    signed = simulate_json("paper-stabilization", "--duration", "0.5", "--init-euler-deg",
                           "0,0,200", "--no-noise", "--model", "rigid-body")
    assert out["sign_selection"] is False and signed["sign_selection"] is True
    # 200 deg yaw: (26) turns the short way (160 deg), (11) the long way (200 deg)
    assert signed["final_error_deg"] < 160.0 < out["final_error_deg"]


def test_option_vehicle(tmp_path: Path) -> None:
    text = DEFAULT_VEHICLE_FILE.read_text(encoding="utf-8")
    assert text.count("8.28e-3") == 2
    path = tmp_path / "heavy.toml"
    path.write_text(text.replace("8.28e-3", "16.56e-3"), encoding="utf-8")  # 2x roll, pitch J
    args = ("paper-stabilization", "--duration", "1", "--no-noise")
    heavy = simulate_json(*args, "--vehicle", str(path))
    default = simulate_json(*args, "--vehicle", str(DEFAULT_VEHICLE_FILE))
    assert heavy["torque_bound_violations"] == 0
    assert heavy["final_error_deg"] != default["final_error_deg"]
    assert default == {**default, **{k: heavy[k] for k in ("kappa", "rho_rad_s")}}


# --- scenario files with [[reference]], [[disturbance]] and [expect] --------------------------

ROLL_STEP_WITH_PUSH = """
name = "roll-step-with-push"
duration_s = 10.0
seed = 3

[initial]
euler_deg = [-28.0, 13.0, -23.0]
height_m = 10.0

[[reference]]
at_s = 2.0
euler_deg = [20.0, 0.0, 0.0]
hold_height = true

[[disturbance]]
at_s = 5.0
duration_s = 0.3
torque_nm = [0.0, 0.0, 0.1]
frame = "body"

[expect]
settle_time_s_max = SETTLE
final_error_deg_max = 2.0
torque_bound_violations = 0
max_rate_over_rho = 1.0
lyapunov_nonincreasing = true
no_ground_contact = true
"""


def test_file_with_step_push_and_expect_passes(tmp_path: Path) -> None:
    path = tmp_path / "roll-step-with-push.toml"
    path.write_text(ROLL_STEP_WITH_PUSH.replace("SETTLE", "9.5"), encoding="utf-8")
    out = simulate_json(str(path))
    assert out["scenario"] == "roll-step-with-push" and out["passed"] is True
    keys = [v["key"] for v in out["expectations"]]
    assert keys == ["settle_time_s_max", "final_error_deg_max", "torque_bound_violations",
                    "max_rate_over_rho", "lyapunov_nonincreasing", "no_ground_contact"]
    settle = out["expectations"][0]
    assert settle["measured"] == out["settle_time_euler_s"] > 5.0  # the push unsettles it
    assert all(v["passed"] and v["text"].endswith(": pass") for v in out["expectations"])


def test_failed_expectation_exits_1_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "too-strict.toml"
    path.write_text(ROLL_STEP_WITH_PUSH.replace("SETTLE", "3.0"), encoding="utf-8")
    proc = sitl("simulate", str(path))
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "settle_time_s_max" in lines[0] and "FAIL" in lines[0]
    out = json.loads(proc.stdout)
    assert out["passed"] is False
    assert [v["key"] for v in out["expectations"] if not v["passed"]] == ["settle_time_s_max"]


def test_bad_file_exits_2_naming_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(ROLL_STEP_WITH_PUSH.replace("SETTLE", "9.5").replace(
        "at_s = 5.0", "at_s = 11.0"), encoding="utf-8")
    proc = sitl("simulate", str(path))
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert f"{path}: disturbance[1].at_s: 11 s is beyond duration_s = 10 s" in lines[0]


def test_builtin_expectations_judged_unless_the_flight_is_changed() -> None:
    out = simulate_json("paper-stabilization")
    assert out["passed"] is True and out["settle_time_euler_s"] == pytest.approx(1.539474,
                                                                                  abs=1e-6)
    short = simulate_json("paper-stabilization", "--duration", "0.5")
    assert "expectations" not in short and "--duration" in short["expectations_skipped"]
    tuned = sitl("simulate", "paper-stabilization", "--kappa", "0.05")  # still judged
    assert tuned.returncode == 1 and "settle_time_s_max" in tuned.stderr
    assert json.loads(tuned.stdout)["kappa"] == 0.05


def test_test_stand_file_on_the_rigid_body_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "stand.toml"
    path.write_text("duration_s = 1.0\ntest_stand = true\n", encoding="utf-8")
    proc = sitl("simulate", str(path), "--model", "rigid-body")
    assert proc.returncode == 2
    assert f"{path}: test_stand:" in proc.stderr and len(proc.stderr.splitlines()) == 1
    assert sitl("simulate", str(path)).returncode == 0


def test_the_readme_regression_example_passes(tmp_path: Path) -> None:
    # The scenario file the README shows first: it must fly and pass as shown.
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = readme[readme.index("## Regression tests"):]
    block = section[section.index("```toml") + len("```toml"):]
    scenario = tmp_path / "roll-step-with-push.toml"
    scenario.write_text(block[:block.index("```")])
    out = tmp_path / "summary.json"
    proc = sitl("simulate", str(scenario), "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(out.read_text())
    assert summary["passed"] is True
    assert {v["key"] for v in summary["expectations"]} == {
        "final_error_deg_max", "max_error_deg_after_s", "torque_bound_violations",
        "max_rate_over_rho", "no_ground_contact"}
