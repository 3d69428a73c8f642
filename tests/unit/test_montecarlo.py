"""The Monte Carlo runner and report in process: seeds per chunk, figures, worst cases
written as scenario files that ``sitl simulate`` replays, the region-of-attraction tilt."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot.law import Gains
from sitl import cli
from sitl.montecarlo import (
    MonteCarloConfig,
    MonteCarloError,
    chunk_initial_states,
    run_chunk,
)
from sitl.montecarlo_cli import run, write_worst_cases
from sitl.montecarlo_report import Aggregate, roa_max_tilt_deg
from sitl.scenario_files import ScenarioFileError, load_scenario_file, scenario_toml

VEHICLE = load_vehicle()
PAPER = Gains.paper()
TIMINGS = ("wall_time_s", "vehicle_steps_per_s")


def config(**changes: object) -> MonteCarloConfig:
    base = MonteCarloConfig(model="rigid-body", law="bounded", cases=120, duration_s=6.0,
                            seed=3, rates_box_rad_s=PAPER.rho_rad_s, gains=PAPER,
                            vehicle=VEHICLE, chunk_cases=32)
    return dataclasses.replace(base, **changes)


def without_timings(report: dict) -> dict:
    return {k: v for k, v in report.items() if k not in TIMINGS}


def test_chunk_streams_are_the_spawned_children_of_the_seed() -> None:
    c = config()
    start, q, w = chunk_initial_states(c, 2)
    child = np.random.SeedSequence(3).spawn(3)[2]
    rng = np.random.default_rng(child)
    u = rng.random((32, 3))
    assert start == 64
    np.testing.assert_allclose(q[:, 3], np.sqrt(u[:, 0]) * np.cos(2 * np.pi * u[:, 2]))
    assert np.all(np.abs(w) <= np.array(PAPER.rho_rad_s))
    last_start, last_q, _ = chunk_initial_states(c, 3)
    assert (last_start, last_q.shape) == (96, (24, 4))
    with pytest.raises(MonteCarloError):
        chunk_initial_states(c, 4)


def test_report_does_not_depend_on_chunk_order() -> None:
    c = config()
    forward, backward = Aggregate(c), Aggregate(c)
    results = [run_chunk(c, i) for i in range(c.chunks)]
    for r in results:
        forward.add(r)
    for r in reversed(results):
        backward.add(r)
    assert without_timings(forward.report(1.0)) == without_timings(backward.report(2.0))


def test_report_keys_and_theorem_1_figures() -> None:
    report = run(config())
    for key in ("cases", "converged_fraction", "settle_time_s", "torque_bound_violations",
                "max_rate_over_rho", "unwinding_fraction", "vehicle_steps_per_s",
                "wall_time_s", "worst_cases"):
        assert key in report
    assert report["cases"] == 120
    assert report["converged_fraction"] == 1.0
    assert report["torque_bound_violations"] == 0
    assert set(report["settle_time_s"]) >= {"p50", "p95", "max"}
    assert report["settle_time_s"]["p50"] <= report["settle_time_s"]["p95"] \
        <= report["settle_time_s"]["max"] < 6.0
    assert len(report["worst_cases"]) == 5
    settles = [case["settle_time_s"] for case in report["worst_cases"]]
    assert settles == sorted(settles, reverse=True)
    assert settles[0] == report["settle_time_s"]["max"]


def test_eq_11_unwinds_and_eq_26_does_not() -> None:
    """From rest, (26) takes the shorter rotation; (11) goes the long way round whenever
    q0 < -cos(45 deg) (the unwinding of Bhat and Bernstein)."""
    rest = config(rates_box_rad_s=(0.0, 0.0, 0.0), cases=200, chunk_cases=100)
    sign = run(rest)
    plain = run(dataclasses.replace(rest, law="no-sign-selection"))
    assert sign["unwinding_fraction"] == 0.0
    assert plain["unwinding_fraction"] > 0.05


def test_eq_31_breaks_the_bounds_beyond_the_linear_region() -> None:
    wide = config(rates_box_rad_s=tuple(2.0 * r for r in PAPER.rho_rad_s))
    assert run(dataclasses.replace(wide, law="unbounded"))["torque_bound_violations"] > 0
    assert run(wide)["torque_bound_violations"] == 0


def test_worst_cases_replay_in_sitl_simulate(tmp_path: Path) -> None:
    c = config(cases=60, duration_s=5.0)
    report = run(c, worst=3)
    write_worst_cases(report, c, tmp_path)
    period = VEHICLE.control_period_s
    for case in report["worst_cases"]:
        out = tmp_path / f"replay-{case['case']}.json"
        assert cli.main(["simulate", case["scenario_file"], "--json", str(out)]) == 0
        replay = json.loads(out.read_text())
        assert replay["noise"] is False and replay["model"] == "rigid-body"
        assert abs(replay["settle_time_s"] - case["settle_time_s"]) <= period + 1e-9


def test_quadrotor_worst_case_replays(tmp_path: Path) -> None:
    c = config(model="quadrotor", cases=16, duration_s=4.0, chunk_cases=16,
               rates_box_rad_s=(0.5, 0.5, 0.2))
    report = run(c, worst=1)
    write_worst_cases(report, c, tmp_path)
    case = report["worst_cases"][0]
    out = tmp_path / "replay.json"
    assert cli.main(["simulate", case["scenario_file"], "--json", str(out)]) == 0
    replay = json.loads(out.read_text())
    assert abs(replay["settle_time_s"] - case["settle_time_s"]) <= VEHICLE.control_period_s


def test_grid_reports_a_region_of_attraction() -> None:
    c = config(model="quadrotor", cases=2, duration_s=6.0, grid_step_deg=45.0,
               chunk_cases=64, rates_box_rad_s=(0.0, 0.0, 0.0))
    report = run(c, max_height_loss_m=5.0)
    grid = report["grid"]
    assert report["cases"] == 9 * 5 * 2
    assert len(grid["ok_fraction"]) == 5 and len(grid["ok_fraction"][0]) == 9
    level = grid["ok_fraction"][2][4]  # roll 0, pitch 0
    assert level == 1.0
    assert grid["max_height_loss_m"][2][0] > 5.0  # upside down: the thrust pulls it down
    assert report["roa_max_tilt_deg"] is not None
    assert 0.0 <= report["roa_max_tilt_deg"] < 90.0


def test_roa_max_tilt_is_below_the_first_failing_tilt() -> None:
    tilt = np.array([[0.0, 10.0, 20.0], [10.0, 14.1, 22.4], [20.0, 22.4, 28.2]])
    ok = np.ones((3, 3), dtype=bool)
    assert roa_max_tilt_deg(tilt, ok) == 28.2
    ok[2, 1] = False  # 22.4 fails somewhere: both 22.4 cells are out
    assert roa_max_tilt_deg(tilt, ok) == 20.0
    ok[0, 0] = False
    assert roa_max_tilt_deg(tilt, ok) is None


def test_config_refuses_what_cannot_run() -> None:
    for changes, needle in (({"law": "pid"}, "law"), ({"cases": 0}, "cases"),
                            ({"duration_s": math.nan}, "duration"),
                            ({"rates_box_rad_s": (1.0, -1.0, 0.0)}, "rate box"),
                            ({"grid_step_deg": 120.0}, "grid")):
        with pytest.raises(MonteCarloError, match=needle):
            config(**changes)


def test_scenario_file_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "case.toml"
    path.write_text(scenario_toml(
        name="case-7", description="a case", model="quadrotor", law="no-sign-selection",
        duration_s=3.5, seed=9, gains=PAPER, euler_deg=(10.0, -20.0, 170.0),
        rates_deg_s=(1.5, -2.0, 3.0), height_m=40.0), encoding="utf-8")
    spec = load_scenario_file(path)
    assert spec.scenario.name == "case-7"
    assert spec.scenario.init_euler_deg == (10.0, -20.0, 170.0)
    assert spec.scenario.init_rates_deg_s == (1.5, -2.0, 3.0)
    assert spec.scenario.altitude_m == 40.0
    assert (spec.model, spec.law, spec.seed, spec.noise) == ("quadrotor", "no-sign-selection",
                                                             9, False)
    assert spec.vehicle().ahrs.float32 is False


@pytest.mark.parametrize(("text", "needle"), [
    ("colour = 'red'\n", "colour: unknown key"),
    ("duration_s = 'long'\n", "duration_s: must be a finite number"),
    ("duration_s = -1.0\n", "duration_s: must be > 0"),
    ("[initial]\neuler_deg = [1.0, 2.0]\n", "initial.euler_deg: must be a list of 3"),
    ("[initial]\nspin = 1\n", "initial.spin: unknown key"),
    ("[gains]\nkappa = 0.5\n", "Theorem 1"),
    ("model = 'helicopter'\n", "model: must be one of"),
    ("seed = -3\n", "seed: must be an integer"),
    ("[vehicle.body]\nmass_kg = -1.0\n", "vehicle:"),
    ("name = \n", "not valid TOML"),
])
def test_bad_scenario_files_name_the_key(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioFileError, match=needle) as err:
        load_scenario_file(path).vehicle()
    assert str(path) in str(err.value)


def test_plots_of_a_grid_run(tmp_path: Path) -> None:
    from sitl.montecarlo_plots import plot_report

    c = config(model="quadrotor", cases=1, duration_s=3.0, grid_step_deg=60.0,
               chunk_cases=64, rates_box_rad_s=(0.0, 0.0, 0.0))
    report = run(c, out_dir=tmp_path)
    paths = plot_report(report, tmp_path)
    for name in ("settle", "roa"):
        assert Path(paths[name]).read_bytes().startswith(b"\x89PNG")


def test_design_chart_spans_kappa_up_to_theorem_1s_bound(tmp_path: Path) -> None:
    from sitl.montecarlo_design import KAPPA_FRACTIONS, RHO_SCALES, design_chart

    chart = design_chart(config(cases=8, duration_s=10.0, chunk_cases=8), out_dir=tmp_path)
    assert chart["kappa_max"] == min(PAPER.gamma_max_nm) / 2.0
    assert [row["rho_scale"] for row in chart["rows"]] == list(RHO_SCALES)
    for row in chart["rows"]:
        assert len(row["kappa"]) == len(KAPPA_FRACTIONS)
        assert row["kappa"][-1] == pytest.approx(chart["kappa_max"])
    # At the nominal rho, kappa_max settles; a tenth of it settles later or not in 10 s.
    fast, slow = chart["rows"][1]["p50"][-1], chart["rows"][1]["p50"][0]
    assert fast is not None and (slow is None or slow > fast)
    assert Path(chart["plot"]).read_bytes().startswith(b"\x89PNG")


def test_euler_angles_of_worst_cases_map_back_even_at_gimbal_lock() -> None:
    from autopilot import quaternion as quat
    from sitl.batch import uniform_quaternions
    from sitl.montecarlo_report import euler_zyx_deg

    qs = list(uniform_quaternions(500, np.random.default_rng(0)))
    qs += [np.array(quat.from_euler_deg((r, p, y))) for r in (-90.0, 30.0, 180.0)
           for p in (90.0, -90.0, 89.9999999) for y in (0.0, 105.6, -18.4)]
    for q in qs:
        back = np.array(quat.from_euler_deg(euler_zyx_deg(q)))
        assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-14
