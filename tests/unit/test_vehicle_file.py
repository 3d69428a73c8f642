"""Any vehicle file gives a Vehicle or one VehicleError line naming the file and the key (defect 6).

Real files in ``tmp_path``, built from the paper's vehicle with one change each.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from support import read_fifo

from airframe.vehicle import DEFAULT_VEHICLE_FILE, VehicleError, load_vehicle

PAPER = DEFAULT_VEHICLE_FILE.read_text(encoding="utf-8")
DEADLINE_S = 10.0


def with_line(key: str, line: str) -> str:
    """The paper's file with the line ``key = ...`` replaced by ``line``."""
    text, n = re.subn(rf"(?m)^{key} = .*$", line, PAPER)
    assert n == 1, key
    return text


def without_table(name: str) -> str:
    return re.sub(rf"(?ms)^\[{name}\]$.*?(?=^\[|\Z)", "", PAPER)


CASES = [
    ("ahrs = 5\n" + without_table("ahrs"), "ahrs must be a table"),
    ("body = [1, 2]\n" + without_table("body"), "body must be a table"),
    (with_line("rate_bias_deg_s", "rate_bias_deg_s = [nan, 0.0, 0.0]"), "ahrs.rate_bias_deg_s[0]"),
    (with_line("rate_bias_deg_s", "rate_bias_deg_s = [0.0, inf, 0.0]"), "ahrs.rate_bias_deg_s[1]"),
    (with_line("rate_hz", "rate_hz = 1e6"), "ahrs.rate_hz"),
    (with_line("rate_hz", "rate_hz = 5.0"), "ahrs.rate_hz"),
    (with_line("rate_hz", "rate_hz = nan"), "ahrs.rate_hz"),
    (with_line("latency_samples", "latency_samples = 1e8"), "ahrs.latency_samples"),
    (with_line("latency_samples", "latency_samples = 100000000"), "ahrs.latency_samples"),
    (with_line("latency_samples", "latency_samples = 39"), "ahrs.latency_samples"),  # > 0.5 s
    (with_line("latency_samples", "latency_samples = -1"), "ahrs.latency_samples"),
    (with_line("float32", "float32 = 1"), "ahrs.float32"),
    (with_line("rate_noise_deg_s", 'rate_noise_deg_s = "0.6"'), "ahrs.rate_noise_deg_s"),
    (with_line("rate_range_deg_s", "rate_range_deg_s = [300.0, 300.0]"), "ahrs.rate_range_deg_s"),
    (with_line("rate_range_deg_s", "rate_range_deg_s = [300.0, 0.0, 300.0]"),
     "ahrs.rate_range_deg_s[1]"),
    (with_line("mass_kg", "mass_kg = -1.0"), "body.mass_kg"),
    (with_line("mass_kg", "mass_kg = 5.0"), "cannot lift"),
    (with_line("mass_kg", "mass_kg = true"), "body.mass_kg"),
    (with_line("mass_kg", "mass_kg = 1" + "0" * 5000), "not valid TOML"),  # int digit limit
    (PAPER.replace("[0.0, 0.0, 15.7e-3]", "[0.0, 0.0, 30e-3]"), "triangle inequality"),
    (PAPER.replace("[0.0, 0.0, 15.7e-3]", "[0.0, 0.0]"), "body.inertia_kg_m2[2]"),
    (PAPER.replace("[0.0, 0.0, 15.7e-3]", '"x"'), "body.inertia_kg_m2[2]"),
    (with_line("arm_length_m", "arm_length_m = 0.0"), "arm_length_m"),
    (with_line("time_constant_s", "time_constant_s = 1e9"), "rotors.time_constant_s"),
    (with_line("physics_substeps", "physics_substeps = 0"), "simulation.physics_substeps"),
    (with_line("physics_substeps", "physics_substeps = 1.5"), "simulation.physics_substeps"),
    (PAPER.replace("[simulation]", "[simulation]\nphysics_substep = 2"),
     "simulation.physics_substep is not a known key"),
    (PAPER + "\n[extra]\nx = 1\n", "extra is not a known key"),
    (with_line("name", "name = 5"), "name"),
    (without_table("rotors"), "rotors.arm_length_m is missing"),
    ("a = " + "[" * 100_000, "not valid TOML"),
    ("name = 'x'\n[body\n", "not valid TOML"),
]


@pytest.mark.parametrize(("text", "fragment"), CASES)
def test_bad_vehicle_files_give_one_clear_line(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "vehicle.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(VehicleError) as info:
        load_vehicle(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and fragment in message, message


@pytest.mark.parametrize(("content", "fragment"), [
    (b"\xff\xfe name", "not UTF-8"),
    (b"#" * (2 << 20), "more than"),
])
def test_bad_bytes_and_sizes(tmp_path: Path, content: bytes, fragment: str) -> None:
    path = tmp_path / "vehicle.toml"
    path.write_bytes(content)
    with pytest.raises(VehicleError, match=fragment):
        load_vehicle(path)


def test_not_a_regular_file(tmp_path: Path) -> None:
    for path in (tmp_path, Path("/dev/null"), tmp_path / "absent.toml"):
        with pytest.raises(VehicleError, match=re.escape(str(path))):
            load_vehicle(path)


def test_a_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "vehicle.toml"
    os.mkfifo(fifo)
    _, error = read_fifo(fifo, load_vehicle, DEADLINE_S)
    assert isinstance(error, VehicleError) and "not a regular file" in str(error)


def test_the_papers_vehicle_and_edge_values_load(tmp_path: Path) -> None:
    assert load_vehicle().ahrs.rate_hz == 76.0
    path = tmp_path / "vehicle.toml"
    path.write_text(with_line("latency_samples", "latency_samples = 38"), encoding="utf-8")
    assert load_vehicle(path).ahrs.latency_samples == 38  # 0.5 s at 76 Hz
    path.write_text(with_line("rate_hz", "rate_hz = 1000"), encoding="utf-8")  # an integer
    assert load_vehicle(path).ahrs.rate_hz == 1000.0
