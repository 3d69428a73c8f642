"""A bad ``--vehicle`` file: one line and exit code 2 from every command line (defect 6)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from support import one_line_error, run_module

from airframe.vehicle import DEFAULT_VEHICLE_FILE

PAPER = DEFAULT_VEHICLE_FILE.read_text(encoding="utf-8")
COMMANDS = [
    ("autopilot",),
    ("sitl", "serve"),
    ("sitl", "simulate", "paper-stabilization"),
    ("gcs", "fly", "paper-stabilization"),
]


def bad_file(tmp_path: Path, kind: str) -> Path:
    path = tmp_path / f"{kind}.toml"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "ahrs-int":
        path.write_text("ahrs = 5\n" + re.sub(r"(?ms)^\[ahrs\]$.*?(?=^\[|\Z)", "", PAPER))
    elif kind == "nan-bias":
        path.write_text(PAPER.replace("rate_bias_deg_s = [0.0, 0.0, 0.0]",
                                      "rate_bias_deg_s = [nan, 0.0, 0.0]"))
    elif kind == "latency":
        path.write_text(PAPER.replace("latency_samples = 0", "latency_samples = 1e8"))
    return path


@pytest.mark.parametrize("kind", ["ahrs-int", "nan-bias", "latency", "fifo"])
@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_bad_vehicle_exits_2_with_one_line(tmp_path: Path, command: tuple[str, ...],
                                           kind: str) -> None:
    path = bad_file(tmp_path, kind)
    r = run_module(*command, "--vehicle", str(path))
    assert r.returncode == 2, r.stderr
    line = one_line_error(r)
    assert str(path) in line, line
    assert r.stdout == ""


@pytest.mark.parametrize(("args", "fragment"), [
    (["--kappa", "1e-6"], "below"),            # under 1 % of Theorem 1's maximum
    (["--rho", "6,6,6"], "ATT_RHO_X"),         # above the 300 deg/s gyro range
    (["--gamma-max", "0.5,0.4,0.15"], "ATT_GMAX_X"),  # above the deliverable 0.443 N m
])
def test_gains_outside_the_table_exit_2(args: list[str], fragment: str) -> None:
    r = run_module("autopilot", *args)
    assert r.returncode == 2, r.stderr
    assert fragment in one_line_error(r)
