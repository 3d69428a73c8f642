"""``gcs export LOG.tlog --out DIR``: a flight log as CSV, for pandas, PlotJuggler or a sheet.

- ``DIR/<MESSAGE_NAME>.csv``, one file per message type: ``t_s`` (the record's timestamp,
  s), the message's fields in wire order (an array as ``field[0]``, ``field[1]``, ...), and
  ``src_system``, ``src_component`` (the simulator's ATTITUDE_QUATERNION, component 25, is
  the AHRS sample; the autopilot's, component 1, its telemetry).
- ``DIR/control_steps.csv``, one row per control step (as ``gcs check-replay`` groups them,
  :func:`gcs.replay.control_steps`): the law's inputs (the AHRS sample ``q0..q3`` and
  ``omega_*_rad_s``, the reference ``q_ref0..3`` and ``thrust``) and outputs (the torques
  before and after saturation, ``lyapunov_w``, the ``saturated`` and ``fault`` bits, the
  motor commands ``motor0..3`` and ``armed``).

Values are written as read (float32 values of the log as exact decimal text).  A log that
cannot be read, holds no record or is damaged is an error (one line, exit code 1); the
intact records of a damaged log are still exported.
"""

from __future__ import annotations

import argparse
import csv
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from gcs.replay import ControlStep, control_steps
from gcs.shell import ToolError
from mavlink_dialect.constants import AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID
from mavlink_dialect.tlog import TlogRecord, read_tlog

STEP_FILE = "control_steps.csv"
AXES = ("x", "y", "z")
STEP_COLUMNS = (
    "t_s", *(f"q{i}" for i in range(4)), *(f"omega_{a}_rad_s" for a in AXES),
    *(f"q_ref{i}" for i in range(4)), "thrust",
    *(f"gamma_unsat_{a}_nm" for a in AXES), *(f"gamma_{a}_nm" for a in AXES),
    "lyapunov_w", "saturated", "fault", *(f"motor{i}" for i in range(4)), "armed",
)


class ExportError(ToolError):
    """The log cannot be exported (unreadable, empty or damaged)."""


def message_columns(msg: Any) -> tuple[list[str], list[Any]]:
    """Column names and values of one message: its fields, arrays flattened."""
    names: list[str] = []
    values: list[Any] = []
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, (list, tuple)):
            names += [f"{name}[{i}]" for i in range(len(value))]
            values += list(value)
        else:
            names.append(name)
            values.append(value.decode("utf-8", "replace") if isinstance(value, bytes)
                          else value)
    return names, values


def steps_with_status(records: Iterable[TlogRecord]) -> Iterator[tuple[ControlStep, Any]]:
    """Each control step with the BA_CONTROLLER_STATUS it was built from (for W and flags).

    :func:`control_steps` keeps the first vehicle BA_CONTROLLER_STATUS after each
    simulator sample; the records are fed to it lazily, so when it yields a step the last
    such status seen here is that step's.
    """
    status: list[Any] = [None]

    def tap() -> Iterator[TlogRecord]:
        for rec in records:
            msg = rec.msg
            kind = msg.get_type()
            if kind == "ATTITUDE_QUATERNION" and msg.get_srcComponent() == SIM_COMPONENT_ID:
                status[0] = None
            elif kind == "BA_CONTROLLER_STATUS" and status[0] is None \
                    and msg.get_srcComponent() == AUTOPILOT_COMPONENT_ID:
                status[0] = msg
            yield rec

    for step in control_steps(tap()):
        yield step, status[0]


def step_row(step: ControlStep, status: Any) -> list[Any]:
    """One row of ``control_steps.csv`` (columns :data:`STEP_COLUMNS`)."""
    return [step.t_us / 1e6, *step.q, *step.omega_rad_s, *step.q_ref, step.thrust,
            *step.gamma_unsat_nm, *step.gamma_nm, status.lyapunov_w, status.saturated,
            status.fault, *step.commands, int(step.armed)]


def export(log: str | Path, out_dir: str | Path) -> tuple[dict[str, int], int, list[str]]:
    """Write the CSV files; returns (records per message type, control steps, damage)."""
    damage: list[str] = []
    records = list(read_tlog(log, on_warning=damage.append))
    if not records:
        raise ExportError(f"{log}: no MAVLink record" + (f" ({damage[0]})" if damage else ""))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    counts: dict[str, int] = {}
    files: dict[str, Any] = {}
    writers: dict[str, Any] = {}
    try:
        for rec in records:
            kind = rec.msg.get_type()
            if kind.startswith("UNKNOWN_") or kind == "BAD_DATA":
                continue
            names, values = message_columns(rec.msg)
            if kind not in writers:
                files[kind] = (out / f"{kind}.csv").open("w", newline="", encoding="utf-8")
                writers[kind] = csv.writer(files[kind])
                writers[kind].writerow(["t_s", *names, "src_system", "src_component"])
            writers[kind].writerow([rec.t_us / 1e6, *values, rec.msg.get_srcSystem(),
                                    rec.msg.get_srcComponent()])
            counts[kind] = counts.get(kind, 0) + 1
    finally:
        for f in files.values():
            f.close()
    steps = 0
    with (out / STEP_FILE).open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(STEP_COLUMNS)
        for step, status in steps_with_status(records):
            writer.writerow(step_row(step, status))
            steps += 1
    return counts, steps, damage


async def cmd_export(args: argparse.Namespace) -> int:
    """``export LOG.tlog --out DIR``."""
    counts, steps, damage = export(args.log, args.out)
    print(f"wrote {len(counts)} message types ({sum(counts.values())} records) and {steps} "
          f"control steps to {args.out}")
    if damage:
        raise ExportError(f"{args.log}: damaged ({len(damage)} span"
                          f"{'s' if len(damage) != 1 else ''} skipped, first: {damage[0]}); "
                          "the intact records were exported")
    return 0
