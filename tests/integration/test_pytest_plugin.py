"""The pytest plugin (gcs/pytest_plugin.py) in a project of its own, run by a real pytest.

A temporary project holds a test file using ``sitl_fly`` and two scenario files collected
as tests; pytest runs in a subprocess (as a user's CI would), with the plugin loaded by
its ``pytest11`` entry point when the environment has it registered, else by ``-p``.
Flights are 2 s of simulated time, one passing and one failing of each kind.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from importlib.metadata import entry_points
from pathlib import Path

import pytest

FLIGHT_TESTS = '''
import pytest


def test_settles(sitl_fly, sitl_stack):
    flight = sitl_fly("paper-stabilization", duration_s=3.0,
                      expect={"final_error_deg_max": 10.0})
    assert flight.passed, flight.report()
    assert flight.series["t_s"][-1] == pytest.approx(3.0, abs=0.02)
    assert flight.summary["settle_time_euler_s"] == pytest.approx(1.539474, abs=1e-5)
    assert {v.key for v in flight.verdicts} >= {"settle_time_s_max", "no_ground_contact"}
    print("STACKS", sitl_stack.stack.started_stacks, "TLOG", flight.tlog_path)


def test_too_strict(sitl_fly, sitl_stack):
    flight = sitl_fly("paper-stabilization", duration_s=2.0,
                      expect={"settle_time_s_max": 0.5})
    print("STACKS", sitl_stack.stack.started_stacks)
    assert flight.passed, flight.report()
'''

SCENARIO = '''
name = "{name}"
duration_s = 2.0
seed = 3
[initial]
euler_deg = [20.0, 0.0, 0.0]
[expect]
settle_time_s_max = {settle}
torque_bound_violations = 0
no_ground_contact = true
'''


def _plugin_args() -> list[str]:
    registered = any(ep.value == "gcs.pytest_plugin" for ep in entry_points(group="pytest11"))
    return [] if registered else ["-p", "gcs.pytest_plugin"]


def _project(tmp_path: Path) -> Path:
    project = tmp_path / "project"
    project.mkdir()
    (project / "test_flights.py").write_text(textwrap.dedent(FLIGHT_TESTS))
    (project / "test_roll_ok.scenario.toml").write_text(SCENARIO.format(name="roll-ok", settle=2.0))
    (project / "test_roll_strict.scenario.toml").write_text(
        SCENARIO.format(name="roll-strict", settle=0.2))
    (project / "roll_not_a_test.toml").write_text("not = toml = at all")
    return project


def _pytest(project: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *_plugin_args(), "-s",
         "-q", "--junitxml", str(project / "junit.xml"), "--basetemp",
         str(project / "tmp"), *args],
        cwd=project, capture_output=True, text=True, timeout=240,
        stdin=subprocess.DEVNULL)


def _check_run(project: Path, proc: subprocess.CompletedProcess[str]) -> str:
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    cases = {c.get("name"): c for c in ET.parse(project / "junit.xml").iter("testcase")}
    assert set(cases) == {"test_settles", "test_too_strict", "test_roll_ok",
                          "test_roll_strict"}, out
    failed = {n for n, c in cases.items() if c.find("failure") is not None}
    assert failed == {"test_too_strict", "test_roll_strict"}, out
    # Each failure names the key with the measured value and the limit
    assert re.search(r"settle_time_s_max: 1\.539 s > 0\.5 s: FAIL", out), out
    assert re.search(r"settle_time_s_max: [\d.]+ s > 0\.2 s: FAIL", out), out
    # ... and its plot (written on failure) and tlog paths, which exist
    plots = re.findall(r"plot: (\S+\.png)", out)
    assert len(set(plots)) >= 2, out
    for plot in plots:
        path = Path(plot)
        assert path.is_file() and path.stat().st_size > 10_000, plot
        assert path.is_relative_to(project / "tmp"), plot
    return out


def test_plugin_flies_over_mavlink_on_one_persistent_stack(tmp_path: Path) -> None:
    project = _project(tmp_path)
    out = _check_run(project, _pytest(project))
    # one stack for the whole session (the scenario files use the same model and vehicle)
    assert re.findall(r"STACKS (\d+)", out) == ["1", "1"], out
    tlogs = re.findall(r"tlog: (\S+\.tlog)", out)
    assert tlogs and all(Path(t).stat().st_size > 1000 for t in tlogs), out


def test_plugin_in_process(tmp_path: Path) -> None:
    project = _project(tmp_path)
    out = _check_run(project, _pytest(project, "--sitl-in-process"))
    assert re.findall(r"STACKS (\d+)", out) == ["0", "0"], out
    assert "tlog:" not in out


def test_a_bad_scenario_file_fails_naming_its_key(tmp_path: Path) -> None:
    project = tmp_path / "bad"
    project.mkdir()
    (project / "test_bad.scenario.toml").write_text(
        'duration_s = 2.0\n[expect]\nsettle_time = 1.0\n')
    # Another tool's TOML named test_*.toml is not a scenario: not collected.
    (project / "test_settings.toml").write_text('url = "http://127.0.0.1"\n')
    proc = _pytest(project, "--sitl-in-process")
    assert proc.returncode == 1, proc.stdout
    assert re.search(r"test_bad\.scenario\.toml: expect\.settle_time: unknown key", proc.stdout), \
        proc.stdout
    assert "test_settings" not in proc.stdout and "1 failed" in proc.stdout, proc.stdout


@pytest.mark.timeout(120)
def test_plugin_import_is_cheap() -> None:
    # Importing the plugin (done by every pytest run of an environment that has it) must
    # not import the stack's heavy modules.
    code = ("import sys, gcs.pytest_plugin; heavy = [m for m in ('numpy', 'matplotlib', "
            "'sitl.simulation', 'gcs.flight_stack', 'pymavlink') if m in sys.modules]; "
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.strip()
    assert out == "[]"


def test_overrides_are_checked_as_the_files_keys(tmp_path: Path) -> None:
    from gcs.flight_stack import SitlSession
    from sitl.scenario_files import ScenarioFileError

    with SitlSession(in_process=True, workdir=tmp_path) as session:
        spec = session.resolve("paper-stabilization", duration_s=1.5, seed=7, kappa=0.06,
                               euler_deg=(10.0, 0.0, 0.0), expect={"settle_time_s_max": 1})
        assert spec.scenario.duration_s == 1.5 and spec.seed == 7
        assert spec.scenario.init_euler_deg == (10.0, 0.0, 0.0)
        assert spec.gains["kappa"] == 0.06 and not spec.expect.is_empty
        for overrides, text in (
                ({"duration_s": -1.0}, r"override duration_s: must be > 0"),
                ({"kappa": 1.0}, r"override kappa: gains: Theorem 1"),
                ({"euler_deg": [1.0, 2.0]}, r"override euler_deg: initial\.euler_deg: "),
                ({"seed": 2**48}, r"override seed: "),
                ({"expect": {"settle": 1.0}}, r"override expect: expect\.settle: unknown key"),
                ({"durations": 1.0}, r"override durations: not a scenario file key")):
            with pytest.raises(ScenarioFileError, match=text):
                session.resolve("paper-stabilization", **overrides)


def test_a_stack_whose_child_died_is_replaced(tmp_path: Path) -> None:
    import os
    import signal
    import time

    from gcs.flight_stack import SitlSession

    with SitlSession(workdir=tmp_path) as session:
        first = session.fly("paper-stabilization", duration_s=0.5)
        again = session.fly("paper-stabilization", duration_s=0.5)
        assert first.stack_pid == again.stack_pid  # the same stack, reset in between
        assert first.summary["final_error_deg"] == again.summary["final_error_deg"]
        [running] = session.stack._running.values()
        assert running.stack.autopilot is not None
        os.kill(running.stack.autopilot.process.pid, signal.SIGKILL)
        deadline = time.monotonic() + 10.0  # the loop thread reaps it
        while running.stack.autopilot.process.returncode is None:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        third = session.fly("paper-stabilization", duration_s=0.5)
        assert third.stack_pid != first.stack_pid
        assert third.summary["final_error_deg"] == first.summary["final_error_deg"]
        assert session.stack.started_stacks == 1


def test_the_readme_example_passes(tmp_path: Path) -> None:
    # examples/test_sitl_plugin.py is the README's example: it must pass as shown
    project = tmp_path / "example"
    project.mkdir()
    example = Path(__file__).resolve().parents[2] / "examples" / "test_sitl_plugin.py"
    (project / example.name).write_text(example.read_text())
    proc = _pytest(project)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "2 passed" in proc.stdout


def test_one_stack_per_model_and_vehicle_key(tmp_path: Path) -> None:
    from gcs.flight_stack import SitlSession

    rigid = tmp_path / "rigid.toml"
    rigid.write_text('model = "rigid-body"\nduration_s = 0.5\n[initial]\n'
                     "euler_deg = [10.0, 0.0, 0.0]\n")
    exact = tmp_path / "exact-ahrs.toml"
    exact.write_text("duration_s = 0.5\n[vehicle.ahrs]\nfloat32 = false\n")
    with SitlSession(workdir=tmp_path / "work") as session:
        quad = session.fly("paper-stabilization", duration_s=0.5)
        body = session.fly(rigid)
        assert body.summary["model"] == "rigid-body" and body.stack_pid != quad.stack_pid
        other = session.fly(exact)  # a third key: the least recently used stack stops
        assert session.stack.started_stacks == 2
        assert other.stack_pid not in (quad.stack_pid, body.stack_pid)
        assert session.fly(rigid).stack_pid == body.stack_pid  # still running, reset
        assert session.fly("paper-stabilization", duration_s=0.5).stack_pid \
            not in (quad.stack_pid, body.stack_pid, other.stack_pid)
