"""``python -m sitl montecarlo`` as a process: the same JSON with one worker, two worker
processes and a local Dask cluster; the files of ``--out``; one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support import free_tcp_port, one_line_error, run_module

from sitl import cli

TIMINGS = ("wall_time_s", "vehicle_steps_per_s")
SMALL = ("--cases", "300", "--chunk-cases", "64", "--duration", "3")


def without_timings(report: dict) -> dict:
    for key in TIMINGS:
        assert report.pop(key) is not None
    return report


def montecarlo(*args: str) -> dict:
    r = run_module("sitl", "montecarlo", *args, "--json", "-", timeout_s=180)
    assert r.returncode == 0, r.stderr
    return without_timings(json.loads(r.stdout))


def in_process(tmp_path: Path, *args: str) -> dict:
    """The same command run in this process (``sitl.cli.main``), for a reference JSON."""
    out = tmp_path / "in-process.json"
    assert cli.main(["montecarlo", *args, "--json", str(out)]) == 0
    return without_timings(json.loads(out.read_text()))


def test_same_json_with_one_and_two_workers(tmp_path: Path) -> None:
    two = montecarlo(*SMALL, "--workers", "2")
    assert two == in_process(tmp_path, *SMALL, "--workers", "1")
    assert two["chunks"] == 5 and two["cases"] == 300
    assert in_process(tmp_path, *SMALL, "--workers", "1", "--seed", "4") != two


def test_same_json_on_a_local_dask_cluster(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  scheduler_port=free_tcp_port(),
                                  dashboard_address=None) as cluster:
        dask = montecarlo(*SMALL, "--scheduler", cluster.scheduler_address)
    assert dask == in_process(tmp_path, *SMALL, "--workers", "1")


def test_out_folder_has_cases_plots_and_replayable_worst_cases(tmp_path: Path) -> None:
    out = tmp_path / "mc"
    report = montecarlo("--cases", "80", "--chunk-cases", "40", "--duration", "4",
                        "--workers", "2", "--worst", "2", "--out", str(out))
    cases = np.load(out / "cases.npy")
    assert cases.shape == (80, len(report["cases_columns"]))
    settle = cases[:, report["cases_columns"].index("settle_time_s")]
    assert settle.max() == report["settle_time_s"]["max"]
    assert (out / "settle.png").read_bytes().startswith(b"\x89PNG")
    worst = report["worst_cases"][0]
    r = run_module("sitl", "simulate", worst["scenario_file"], "--json", "-")
    assert r.returncode == 0, r.stderr
    assert abs(json.loads(r.stdout)["settle_time_s"] - worst["settle_time_s"]) <= 1 / 76 + 1e-9


@pytest.mark.parametrize(("args", "needle"), [
    (["--cases", "0"], "--cases"),
    (["--law", "pid"], "--law"),
    (["--rates-deg-s", "-1,0,0"], "--rates-deg-s"),
    (["--kappa", "0.5"], "Theorem 1"),
    (["--grid-roll-pitch-deg", "120"], "--grid-roll-pitch-deg"),
    (["--vehicle", "/nonexistent/v.toml"], "nonexistent"),
    (["--workers", "0"], "--workers"),
])
def test_bad_options_give_one_line_and_exit_2(args: list[str], needle: str) -> None:
    r = run_module("sitl", "montecarlo", *args)
    assert r.returncode == 2
    assert needle in one_line_error(r)
    assert r.stdout == ""


def test_unreachable_scheduler_is_one_line() -> None:
    pytest.importorskip("distributed")
    r = run_module("sitl", "montecarlo", "--cases", "10", "--scheduler",
                   f"tcp://127.0.0.1:{free_tcp_port()}", timeout_s=60)
    assert r.returncode == 2
    assert "Dask scheduler" in one_line_error(r)


def test_simulate_bad_scenario_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("duration_s = 'long'\n", encoding="utf-8")
    r = run_module("sitl", "simulate", str(bad))
    assert r.returncode == 2
    line = one_line_error(r)
    assert str(bad) in line and "duration_s" in line
