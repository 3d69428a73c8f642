"""Scenario files: every key parsed, every refusal named ``FILE: KEY: RULE``."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from autopilot.law import BoundedLaw
from sitl.disturbance import Disturbance, Frame
from sitl.expectations import Expect, judge, passed
from sitl.reference_profile import Profile, Ramp, Segment, Sine
from sitl.scenario_files import (
    ScenarioFileError,
    builtin_files,
    load_scenario_file,
    resolve_scenario,
    scenario_gains,
)
from sitl.scenarios import Reference
from sitl.simulation import Model, simulate

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "scenario_files.md"

FULL = """
name = "full"
description = "every key"
model = "quadrotor"
law = "no-sign-selection"
duration_s = 12.0
seed = 281474976710655
noise = false
test_stand = true
rate_range_deg_s = [250.0, 250, 200.0]

[vehicle.ahrs]
float32 = false

[gains]
kappa = 0.05
rho = [4.0, 4.0, 1.5]
gamma_max = [0.3, 0.3, 0.12]

[initial]
euler_deg = [-28.0, 13.0, -23.0]
rates_deg_s = [1.0, 2.0, 3.0]
height_m = 20.0

[[reference]]
at_s = 6.0
yaw_deg = { offset = 9.0, amplitude = 9.0, period_s = 30.0 }
hold_height = true

[[reference]]
at_s = 2.0
euler_deg = [20.0, 0.0, 0.0]
thrust = 0.58

[[reference]]
at_s = 8.0
pitch_deg = { to = 10, ramp_s = 2.0 }
roll_deg = { amplitude = 5.0, period_s = 4.0 }

[[disturbance]]
at_s = 8.0
duration_s = 0.3
torque_nm = [0.0, 0.0, 0.12]
frame = "body"

[[disturbance]]
at_s = 9.0
duration_s = 1.0
force_n = [1.0, 0.0, 0.0]
frame = "world"

[expect]
settle_time_s_max = 2.0
final_error_deg_max = 1.0
max_error_deg_after_s = { after_s = 3.0, max_deg = 5.0 }
torque_bound_violations = 0
max_rate_over_rho = 1.0
lyapunov_nonincreasing = true
no_ground_contact = true
"""


def write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_every_key_is_read(tmp_path: Path) -> None:
    spec = load_scenario_file(write(tmp_path, FULL))
    s = spec.scenario
    assert (s.name, s.description, s.duration_s) == ("full", "every key", 12.0)
    assert (spec.model, spec.law, spec.seed, spec.noise) == ("quadrotor", "no-sign-selection",
                                                             2**48 - 1, False)
    assert s.test_stand is True and s.rate_range_deg_s == (250.0, 250.0, 200.0)
    assert spec.gains == {"kappa": 0.05, "rho": (4.0, 4.0, 1.5), "gamma_max": (0.3, 0.3, 0.12)}
    assert (s.init_euler_deg, s.init_rates_deg_s, s.altitude_m) == (
        (-28.0, 13.0, -23.0), (1.0, 2.0, 3.0), 20.0)
    assert spec.vehicle().ahrs.float32 is False
    assert s.reference == Profile((  # sorted by at_s
        Segment(2.0, 20.0, 0.0, 0.0, thrust=0.58),
        Segment(6.0, yaw_deg=Sine(9.0, 9.0, 30.0), hold_height=True),
        Segment(8.0, roll_deg=Sine(0.0, 5.0, 4.0), pitch_deg=Ramp(10.0, 2.0))))
    assert s.disturbances == (
        Disturbance(8.0, 0.3, (0.0, 0.0, 0.12), (0.0, 0.0, 0.0), Frame.BODY),
        Disturbance(9.0, 1.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), Frame.WORLD))
    assert spec.expect == Expect(settle_time_s_max=2.0, final_error_deg_max=1.0,
                                 max_error_after_s=3.0, max_error_deg_max=5.0,
                                 torque_bound_violations=0, max_rate_over_rho=1.0,
                                 lyapunov_nonincreasing=True, no_ground_contact=True)


def test_defaults_of_an_empty_file(tmp_path: Path) -> None:
    spec = load_scenario_file(write(tmp_path, "", "empty.toml"))
    s = spec.scenario
    assert s.name == "empty" and s.duration_s == 10.0 and s.altitude_m == 10.0
    assert s.reference == Reference() and s.disturbances == () and not s.test_stand
    assert (spec.model, spec.law, spec.seed, spec.noise) == (None, None, None, None)
    assert spec.expect.is_empty and spec.gains == {} and spec.vehicle_overrides == {}


def test_one_entry_of_steps_and_sines_is_a_reference(tmp_path: Path) -> None:
    text = "duration_s = 60.0\n[[reference]]\nat_s = 1.0\nroll_deg = 5.0\n" \
           "yaw_deg = { offset = 9.0, amplitude = 9.0, period_s = 30.0 }\n"
    ref = load_scenario_file(write(tmp_path, text)).scenario.reference
    assert ref == Reference(offset_deg=(5.0, 0.0, 9.0), amplitude_deg=(0.0, 0.0, 9.0),
                            period_s=30.0, start_s=1.0)


E = "[expect]\n"
R = "duration_s = 12.0\n[[reference]]\n"
D = "duration_s = 12.0\n[[disturbance]]\n"


@pytest.mark.parametrize(("text", "needle"), [
    ("colour = 'red'\n", "colour: unknown key"),
    ("duration_s = 'long'\n", "duration_s: must be a finite number, got 'long'"),
    ("duration_s = 0\n", "duration_s: must be > 0"),
    ("duration_s = 4000.0\n", "duration_s: at most 3600 s"),
    ("seed = 281474976710656\n", "seed: must be an integer 0 <= seed < 2**48"),
    ("seed = 1.5\n", "seed: must be an integer"),
    # the limits of the reset over MAVLink, so that a file flies on a running stack too
    ("[initial]\neuler_deg = [0.0, 120.0, 0.0]\n",
     "initial.euler_deg[1]: the pitch must be within +-90 deg, got 120"),
    ("[initial]\neuler_deg = [-181.0, 0.0, 0.0]\n", "initial.euler_deg[0]: the roll must be"),
    ("[initial]\nrates_deg_s = [0.0, 0.0, 2500.0]\n",
     "initial.rates_deg_s[2]: must be within +-2000 deg/s"),
    ("[initial]\nheight_m = 20000.0\n", "initial.height_m: at most 10000 m, got 20000"),
    ("noise = 1\n", "noise: must be true or false"),
    ("test_stand = 'yes'\n", "test_stand: must be true or false"),
    ("model = 'rigid-body'\ntest_stand = true\n", "test_stand: locks the quadrotor's"),
    ("rate_range_deg_s = [250.0, 0.0, 250.0]\n", "rate_range_deg_s[1]: must be > 0"),
    ("law = 'pid'\n", "law: must be one of"),
    ("name = 5\n", "name: must be a printable string"),
    ("[gains]\nrho = [1.0, 2.0]\n", "gains.rho: must be a list of 3 numbers"),
    ("gains = 3\n", "gains: must be a table"),
    ("[initial]\nheight_m = -1.0\n", "initial.height_m: must be >= 0"),
    ("[initial]\neuler_deg = [0.0, nan, 0.0]\n", "initial.euler_deg[1]: must be a finite"),
    ("reference = 3\n", "reference: must be an array of tables"),
    (R + "roll_deg = 5.0\n", "reference[1].at_s: missing"),
    (R + "at_s = 1.0\n", "reference[1]: names nothing"),
    (R + "at_s = 1.0\nspin = 2\n", "reference[1].spin: unknown key"),
    (R + "at_s = 13.0\nroll_deg = 1.0\n", "reference[1].at_s: 13 s is beyond duration_s = 12 s"),
    (R + "at_s = -1.0\nroll_deg = 1.0\n", "reference[1].at_s: must be >= 0"),
    (R + "at_s = 1.0\nroll_deg = 1.0\n[[reference]]\nat_s = 2.0\n"
     "yaw_deg = { offset = 1.0, amplitude = 2.0, period_s = 0.0 }\n",
     "reference[2].yaw_deg.period_s: must be > 0, got 0"),
    (R + "at_s = 1.0\npitch_deg = { to = 5.0, ramp_s = -2.0 }\n",
     "reference[1].pitch_deg.ramp_s: must be > 0"),
    (R + "at_s = 1.0\npitch_deg = { to = 5.0 }\n", "reference[1].pitch_deg: must be a number"),
    (R + "at_s = 1.0\nroll_deg = 'up'\n", "reference[1].roll_deg: must be a finite number"),
    (R + "at_s = 1.0\neuler_deg = [1.0, 2.0, 3.0]\nroll_deg = 4.0\n",
     "reference[1].roll_deg: euler_deg already sets it"),
    (R + "at_s = 1.0\nthrust = 1.2\n", "reference[1].thrust: must be within 0..1"),
    (R + "at_s = 1.0\nthrust = 0.5\nhold_height = true\n",
     "reference[1].hold_height: thrust and hold_height exclude each other"),
    (R + "at_s = 1.0\nhold_height = 1\n", "reference[1].hold_height: must be true or false"),
    (D + "duration_s = 1.0\ntorque_nm = [0.1, 0.0, 0.0]\n", "disturbance[1].at_s: missing"),
    (D + "at_s = 1.0\ntorque_nm = [0.1, 0.0, 0.0]\n", "disturbance[1].duration_s: missing"),
    (D + "at_s = 1.0\nduration_s = 0.0\ntorque_nm = [0.1, 0.0, 0.0]\n",
     "disturbance[1].duration_s: must be > 0"),
    (D + "at_s = 14.0\nduration_s = 1.0\ntorque_nm = [0.1, 0.0, 0.0]\n",
     "disturbance[1].at_s: 14 s is beyond duration_s = 12 s"),
    (D + "at_s = 1.0\nduration_s = 1.0\n", "disturbance[1]: pushes with nothing"),
    (D + "at_s = 1.0\nduration_s = 1.0\ntorque_nm = [0.1, 0.0]\n",
     "disturbance[1].torque_nm: must be a list of 3"),
    (D + "at_s = 1.0\nduration_s = 1.0\ntorque_nm = [0.1, 0.0, 0.0]\nframe = 'ned'\n",
     "disturbance[1].frame: must be \"body\""),
    (D + "at_s = 1.0\nduration_s = 1.0\ntorque_nm = [0.1, 0.0, 0.0]\nwhen = 2\n",
     "disturbance[1].when: unknown key"),
    (D + "at_s = 1.0\nduration_s = 1.0\ntorque_nm = [5.0, 0.0, 0.0]\n",
     "disturbance[1]: torque x 5 N m beyond"),
    ("expect = 2\n", "expect: must be a table"),
    (E + "settle_time = 2.0\n", "expect.settle_time: unknown key"),
    (E + "settle_time_s_max = -1.0\n", "expect.settle_time_s_max: must be >= 0"),
    (E + "final_error_deg_max = 'small'\n", "expect.final_error_deg_max: must be a finite"),
    (E + "max_rate_over_rho = -0.5\n", "expect.max_rate_over_rho: must be >= 0"),
    (E + "torque_bound_violations = -1\n", "expect.torque_bound_violations: must be an integer"),
    (E + "torque_bound_violations = 0.5\n", "expect.torque_bound_violations: must be an int"),
    (E + "max_error_deg_after_s = 5.0\n", "expect.max_error_deg_after_s: must be a table"),
    (E + "max_error_deg_after_s = { after_s = 3.0 }\n",
     "expect.max_error_deg_after_s.max_deg: missing"),
    (E + "max_error_deg_after_s = { after_s = 3.0, max_deg = -5.0 }\n",
     "expect.max_error_deg_after_s.max_deg: must be >= 0"),
    (E + "max_error_deg_after_s = { after_s = 3.0, max_deg = 5.0, min = 1 }\n",
     "expect.max_error_deg_after_s.min: unknown key"),
    (E + "lyapunov_nonincreasing = 1\n", "expect.lyapunov_nonincreasing: must be true or"),
    (E + "no_ground_contact = 'yes'\n", "expect.no_ground_contact: must be true or false"),
    ("name = \n", "not valid TOML"),
])
def test_refusals_name_file_key_and_rule(tmp_path: Path, text: str, needle: str) -> None:
    path = write(tmp_path, text, "bad.toml")
    with pytest.raises(ScenarioFileError) as err:
        load_scenario_file(path).vehicle()
    message = str(err.value)
    assert message.startswith(f"{path}: "), message
    assert needle in message, message
    assert "\n" not in message


def test_builtin_files_and_resolve() -> None:
    files = builtin_files()
    assert set(files) == {"paper-stabilization", "paper-disturbance", "paper-tracking",
                          "gyro-saturation", "slew-limit"}
    for name, path in files.items():
        spec = resolve_scenario(name)
        assert spec.scenario.name == name == path.stem
        assert spec.path == path and not spec.expect.is_empty
        assert resolve_scenario(str(path)).scenario == spec.scenario
    with pytest.raises(ScenarioFileError, match="neither a built-in scenario"):
        resolve_scenario("no-such-scenario")
    with pytest.raises(ScenarioFileError, match="no such scenario file"):
        resolve_scenario("/nonexistent/x.toml")


def doc_example() -> str:
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("## A complete example"):]
    match = re.search(r"```toml\n(.*?)```", section, re.S)
    assert match is not None
    return match.group(1)


def test_the_documented_example_flies_and_passes(tmp_path: Path) -> None:
    spec = load_scenario_file(write(tmp_path, doc_example(), "roll-step-with-push.toml"))
    traj = simulate(spec.scenario, BoundedLaw(scenario_gains(spec.gains)), spec.vehicle(),
                    model=Model(spec.model), seed=spec.seed or 0, noise=bool(spec.noise))
    verdicts = judge(traj, spec.expect)
    assert len(verdicts) == 7 and passed(verdicts), [v.text for v in verdicts]


def test_every_documented_toml_snippet_parses(tmp_path: Path) -> None:
    """The doc's other snippets (vehicle overrides, a ramp) are valid files too."""
    text = DOC.read_text(encoding="utf-8")
    snippets = re.findall(r"```toml\n(.*?)```", text, re.S)
    assert len(snippets) >= 3
    for i, snippet in enumerate(snippets):
        spec = load_scenario_file(write(tmp_path, snippet, f"s{i}.toml"))
        assert math.isfinite(spec.scenario.duration_s)
        spec.vehicle()


def test_documented_keys_are_the_keys_read() -> None:
    """Every key the loader knows appears in the format reference."""
    from sitl import scenario_files, scenario_tables
    from sitl.expectations import KEYS

    text = DOC.read_text(encoding="utf-8")
    keys = (set(scenario_files._TOP) | set(scenario_tables.REFERENCE_KEYS)
            | set(scenario_tables.DISTURBANCE_KEYS) | set(KEYS)
            | {k for keys in scenario_files._TABLES.values() for k in keys})
    missing = sorted(k for k in keys if f"`{k}`" not in text and f"[{k}]" not in text
                     and f"[[{k}]]" not in text)
    assert not missing, missing


def test_the_documented_python_snippet_runs(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    write(tmp_path, doc_example(), "roll-step-with-push.toml")
    text = DOC.read_text(encoding="utf-8")
    match = re.search(r"```python\n(.*?)```", text, re.S)
    assert match is not None
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(match.group(1), str(DOC), "exec"), namespace)  # noqa: S102 - our own doc
    assert namespace["passed"](namespace["verdicts"])
