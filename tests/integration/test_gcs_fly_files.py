"""``gcs fly FILE``: a scenario file flown over MAVLink, its ``[expect]`` judged as in process.

``gcs fly`` joins the autopilot's lockstep gate (MAV_CMD_BA_GCS_LOCKSTEP): each control
step waits for the ground station, so every setpoint and push lands at the step it is
meant for.  Measured on the roll-step-with-push file below (a roll step at 2 s, a body push
at 5 s, a world yaw push at 6 s, the airframe 0.5 kg through ``[vehicle]``, seed 3, noise
on), 4 flights against ``sitl simulate``: the 4 summaries identical but for the wall clock,
and every verdict's figure within float32 of the in-process one (final error 2.7838 deg,
3.7e-6 deg apart; the error after 4 s 3.3e-6 deg; settling 7.316 s, 4.7e-7 s, the
summary's rounding; max rate over rho 1.4e-8; W's rise 1.8e-9 J; lowest height 0.28 mm,
the wire's millimetres).  Outside the gate (before it existed) the same flights were up to
0.019 deg and 0.088 m apart: the roll step one or two periods late on a busy machine.  The
tolerances below are about 30 times the measured differences.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from support import one_line_error, run_module

from mavlink_dialect.tlog import read_tlog

ROLL_STEP = """\
name = "roll-step-with-push"
duration_s = 8.0
seed = 3
[initial]
height_m = 30.0
[vehicle.body]
mass_kg = 0.5
[[reference]]
at_s = 2.0
roll_deg = 20.0
[[disturbance]]
at_s = 5.0
duration_s = 0.25
torque_nm = [0.05, 0.0, 0.0]
frame = "body"
[[disturbance]]
at_s = 6.0
duration_s = 0.2
torque_nm = [0.0, 0.0, 0.03]
frame = "world"
[expect]
settle_time_s_max = 7.5
final_error_deg_max = 1.0
max_error_deg_after_s = { after_s = 4.0, max_deg = 30.0 }
torque_bound_violations = 0
max_rate_over_rho = 1.0
lyapunov_nonincreasing = true
no_ground_contact = true
"""
"""Every expectation passes but ``final_error_deg_max`` (about 1.5 deg > 1 deg)."""
TOLERANCE = {"settle_time_s_max": 1e-5, "final_error_deg_max": 1e-4,
             "max_error_deg_after_s": 1e-4, "torque_bound_violations": 0.0,
             "max_rate_over_rho": 1e-6, "lyapunov_nonincreasing": 1e-7,
             "no_ground_contact": 0.01}
WALL_CLOCK_KEYS = {"wall_time_s", "real_time_factor"}
HOLD = """\
name = "tilted-height-hold"
duration_s = 6.0
seed = 2
[initial]
height_m = 20.0
[[reference]]
at_s = 0.0
{thrust}
[[reference]]
at_s = 1.0
roll_deg = 15.0
[expect]
no_ground_contact = true
"""


def run_json(tool: str, *args: str) -> tuple[dict[str, Any], Any]:
    sub = "fly" if tool == "gcs" else "simulate"
    r = run_module(tool, sub, *args, "--json", "-", timeout_s=180.0)
    assert r.returncode in (0, 1), r.stderr
    return json.loads(r.stdout), r


def write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


@pytest.mark.timeout(300)
def test_file_over_mavlink_judges_as_sitl_simulate(tmp_path: Path) -> None:
    file = write(tmp_path, "roll-step.toml", ROLL_STEP)
    ref, ref_run = run_json("sitl", file)
    flown, fly_run = run_json("gcs", file)
    assert flown["transport"] == "mavlink" and flown["passed"] is ref["passed"] is False
    assert [v["key"] for v in flown["expectations"]] == list(TOLERANCE)
    for a, b in zip(flown["expectations"], ref["expectations"], strict=True):
        assert a["key"] == b["key"] and a["passed"] == b["passed"], (a, b)
        assert abs(a["measured"] - b["measured"]) <= TOLERANCE[a["key"]], (a, b)
    assert ref_run.returncode == fly_run.returncode == 1
    assert fly_run.stderr.splitlines() == [
        f"gcs fly: expectation failed: {v['text']}"
        for v in flown["expectations"] if not v["passed"]]
    assert "final_error_deg_max" in fly_run.stderr and "Traceback" not in fly_run.stderr
    again, _ = run_json("gcs", file)  # in the lockstep gate: the same flight, to the bit
    assert {k: v for k, v in again.items() if k not in WALL_CLOCK_KEYS} == \
        {k: v for k, v in flown.items() if k not in WALL_CLOCK_KEYS}


@pytest.mark.timeout(300)
def test_hold_height_holds_and_hover_thrust_sinks_when_tilted(tmp_path: Path) -> None:
    hold = write(tmp_path, "hold.toml", HOLD.format(thrust="hold_height = true"))
    hover = write(tmp_path, "hover.toml", HOLD.format(thrust="thrust = 0.5833"))
    tlog = tmp_path / "hold.tlog"
    flown, _ = run_json("gcs", hold, "--tlog", str(tlog))
    ref, _ = run_json("sitl", hold)
    (lowest,) = flown["expectations"]
    assert lowest["measured"] == pytest.approx(20.0, abs=0.2)  # baro-estimated hold: 4 cm
    assert lowest["measured"] == pytest.approx(ref["expectations"][0]["measured"], abs=0.2)
    masks = {r.msg.type_mask & 64 for r in read_tlog(tlog)
             if r.msg.get_type() == "SET_ATTITUDE_TARGET"}
    assert masks == {64}  # every setpoint: thrust ignored, the height held
    sunk, _ = run_json("gcs", hover)
    assert sunk["expectations"][0]["measured"] < 17.5  # 15 deg of tilt at hover thrust
    assert flown["final_error_deg"] < 1.0 and sunk["final_error_deg"] < 1.0


@pytest.mark.timeout(120)
def test_rigid_body_over_mavlink_settles_as_in_process() -> None:
    flown, _ = run_json("gcs", "paper-stabilization", "--model", "rigid-body")
    ref, _ = run_json("sitl", "paper-stabilization", "--model", "rigid-body")
    assert flown["model"] == ref["model"] == "rigid-body"
    assert abs(flown["settle_time_euler_s"] - ref["settle_time_euler_s"]) <= 1 / 76 + 1e-9


@pytest.mark.parametrize(("text", "needle"), [
    ('law = "unbounded"\n', "law: gcs fly flies the autopilot's bounded law (26)/(28); "
     "'unbounded' flies in process only (sitl simulate)"),
    ('bogus = 1\n', "bogus: unknown key"),
    ('model = "rigid-body"\ntest_stand = true\n', "test_stand: locks the quadrotor's"),
    ('[gains]\nkappa = 0.5\n', "gains:"),
])
def test_files_gcs_fly_cannot_fly_are_one_line_exit_2(tmp_path: Path, text: str,
                                                       needle: str) -> None:
    file = write(tmp_path, "bad.toml", "duration_s = 1.0\n" + text)
    r = run_module("gcs", "fly", file, timeout_s=60.0)
    assert r.returncode == 2
    line = one_line_error(r)
    assert line.startswith("gcs fly: error: ") and needle in line and file in line, line
