"""``gcs export``: a lockstep flight log as CSV, checked against the log (issue 12, item 6)."""

from __future__ import annotations

import csv
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from gcs.export import STEP_COLUMNS
from gcs.replay import control_steps
from mavlink_dialect.constants import AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID
from mavlink_dialect.tlog import read_tlog
from tests.support import one_line_error, run_module

Run = Callable[..., subprocess.CompletedProcess[str]]


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The autopilot's log of ``gcs fly paper-stabilization`` (lockstep)."""
    path = tmp_path_factory.mktemp("export") / "flight.tlog"
    r = run_module("gcs", "fly", "paper-stabilization", "--tlog", str(path), "--json",
                   str(path.with_suffix(".json")), timeout_s=120)
    assert r.returncode == 0, r.stderr
    return path


def _rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        return list(reader.fieldnames or []), rows


def test_export_writes_one_row_per_control_step(flight_log: Path, tmp_path: Path) -> None:
    r = run_module("gcs", "export", str(flight_log), "--out", str(tmp_path / "csv"))
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    records = list(read_tlog(flight_log))
    incomplete: list[int] = []
    steps = list(control_steps(records, incomplete=incomplete))
    samples = [rec for rec in records if rec.msg.get_type() == "ATTITUDE_QUATERNION"
               and rec.msg.get_srcComponent() == SIM_COMPONENT_ID]
    assert len(steps) > 100 and len(steps) == len(samples) - len(incomplete)
    assert len(incomplete) <= 1  # at most the last sample, cut by the end of the flight
    header, rows = _rows(tmp_path / "csv" / "control_steps.csv")
    assert tuple(header) == STEP_COLUMNS
    assert len(rows) == len(steps)
    statuses = [rec for rec in records if rec.msg.get_type() == "BA_CONTROLLER_STATUS"
                and rec.msg.get_srcComponent() == AUTOPILOT_COMPONENT_ID]
    w_logged = {st.msg.lyapunov_w for st in statuses}
    for row, step in zip(rows, steps, strict=True):
        assert float(row["t_s"]) == step.t_us / 1e6
        assert [float(row[f"q{i}"]) for i in range(4)] == list(step.q)
        assert [float(row[f"omega_{a}_rad_s"]) for a in "xyz"] == list(step.omega_rad_s)
        assert [float(row[f"q_ref{i}"]) for i in range(4)] == list(step.q_ref)
        assert float(row["thrust"]) == step.thrust
        assert [float(row[f"gamma_{a}_nm"]) for a in "xyz"] == list(step.gamma_nm)
        assert [float(row[f"gamma_unsat_{a}_nm"]) for a in "xyz"] == list(step.gamma_unsat_nm)
        assert [float(row[f"motor{i}"]) for i in range(4)] == list(step.commands)
        assert row["armed"] == str(int(step.armed))
        assert float(row["lyapunov_w"]) in w_logged
        assert int(row["saturated"]) in range(8) and row["fault"].isdigit()
    assert any(row["armed"] == "1" for row in rows)
    assert any(float(row["motor0"]) > 0.0 for row in rows)


def test_export_writes_one_file_per_message_type(flight_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "csv"
    assert run_module("gcs", "export", str(flight_log), "--out", str(out)).returncode == 0
    records = list(read_tlog(flight_log))
    kinds = {rec.msg.get_type() for rec in records}
    assert {p.stem for p in out.glob("*.csv")} == kinds | {"control_steps"}
    header, rows = _rows(out / "HIL_ACTUATOR_CONTROLS.csv")
    assert header == ["t_s", "time_usec", *(f"controls[{i}]" for i in range(16)), "mode",
                      "flags", "src_system", "src_component"]
    logged = [rec for rec in records if rec.msg.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len(rows) == len(logged)
    for row, rec in zip(rows, logged, strict=True):
        assert float(row["t_s"]) == rec.t_us / 1e6
        assert [float(row[f"controls[{i}]"]) for i in range(16)] == list(rec.msg.controls)
        assert int(row["mode"]) == rec.msg.mode
    header, rows = _rows(out / "BA_CONTROLLER_STATUS.csv")
    assert header[:3] == ["t_s", "time_usec", "gamma_unsat_nm[0]"] and "lyapunov_w" in header
    logged = [rec.msg for rec in records if rec.msg.get_type() == "BA_CONTROLLER_STATUS"]
    assert [float(row["lyapunov_w"]) for row in rows] == [m.lyapunov_w for m in logged]
    _, rows = _rows(out / "STATUSTEXT.csv")
    assert all(isinstance(row["text"], str) for row in rows)


def test_export_of_a_missing_or_damaged_log_is_one_line(flight_log: Path,
                                                        tmp_path: Path) -> None:
    r = run_module("gcs", "export", str(tmp_path / "missing.tlog"), "--out", str(tmp_path))
    assert r.returncode == 1 and "cannot read" in one_line_error(r)
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(bytes(range(256)) * 8)
    r = run_module("gcs", "export", str(junk), "--out", str(tmp_path / "junk"))
    assert r.returncode == 1 and "no MAVLink record" in one_line_error(r)
    assert not (tmp_path / "junk").exists()
    data = bytearray(flight_log.read_bytes())
    # Damage the payload of a known message near the middle: its CRC then fails.  (Bytes
    # over a frame's header alone can turn it into an unknown message id, which the
    # reader rightly yields as a foreign message when the records around it are intact.)
    pos = 0
    for rec in read_tlog(flight_log):
        if pos >= len(data) // 2 and rec.raw[0] == 0xFD and len(rec.raw) >= 10 + 32 + 2:
            break
        pos += 8 + len(rec.raw)
    payload = pos + 8 + 10  # the timestamp, then the MAVLink 2 header
    data[payload:payload + 32] = b"\xff" * 32
    damaged = tmp_path / "damaged.tlog"
    damaged.write_bytes(bytes(data))
    r = run_module("gcs", "export", str(damaged), "--out", str(tmp_path / "damaged"))
    assert r.returncode == 1 and "damaged" in one_line_error(r)
    _, rows = _rows(tmp_path / "damaged" / "control_steps.csv")
    assert len(rows) > 100  # the intact records are still exported
