"""pymavlink's stock tools on an autopilot flight log (issue 12, items 4 and 5).

A lockstep flight log read by a real ``mavlogdump.py`` (a subprocess): stamped with today's
date (one time base), the law's internals on NAMED_VALUE_FLOAT / DEBUG_VECT with no
dialect, and BA_CONTROLLER_STATUS decoded with ``--dialect bounded_attitude`` once
``python -m mavlink_dialect --install DIR`` has put the module where pymavlink looks.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import time
from pathlib import Path

import pymavlink
import pytest

from autopilot.telemetry import DEBUG_VECTS, NAMED_VALUES
from sitl.processes import free_udp_port
from sitl.stack import Stack

MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"


async def _fly(log_dir: Path) -> None:
    async with Stack(gcs_port=free_udp_port(), lockstep=True, log_dir=str(log_dir)):
        await asyncio.sleep(3.0)  # lockstep: several simulated seconds


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, set[str]]:
    log_dir = tmp_path_factory.mktemp("lockstep")
    days = {time.strftime("%Y-%m-%d")}
    asyncio.run(_fly(log_dir))
    days.add(time.strftime("%Y-%m-%d"))  # the run may cross midnight
    logs = sorted(log_dir.glob("*.tlog"))
    assert len(logs) == 1
    return logs[0], days


def _dump(log: Path, *args: str, env: dict[str, str] | None = None) -> list[str]:
    r = subprocess.run([sys.executable, str(MAVLOGDUMP), *args, str(log)], capture_output=True,
                       text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    return r.stdout.splitlines()


def test_lockstep_log_is_stamped_with_today(flight_log: tuple[Path, set[str]]) -> None:
    log, days = flight_log
    lines = _dump(log, "--types", "HEARTBEAT")
    assert lines, "no HEARTBEAT in the flight log"
    assert all(line[:10] in days for line in lines), (days, lines[0], lines[-1])


def test_internals_on_standard_messages_without_dialect(
        flight_log: tuple[Path, set[str]]) -> None:
    lines = _dump(flight_log[0], "--types", "NAMED_VALUE_FLOAT,DEBUG_VECT")
    for name in (*NAMED_VALUES, *DEBUG_VECTS):
        assert any(f"name : {name}," in line for line in lines), f"{name} not in the dump"
    assert all(len(name) <= 10 for name in (*NAMED_VALUES, *DEBUG_VECTS))
    assert not any("UNKNOWN" in line for line in lines)


def test_installed_dialect_decodes_ba_messages(flight_log: tuple[Path, set[str]],
                                               tmp_path: Path) -> None:
    # A private copy of pymavlink (symlinks) stands for the installed one: the test never
    # writes into the environment's site-packages.
    real = Path(pymavlink.__file__).parent
    overlay = tmp_path / "pymavlink"
    overlay.mkdir()
    for entry in real.iterdir():
        if entry.name != "dialects":
            (overlay / entry.name).symlink_to(entry)
    (overlay / "dialects").mkdir()
    for entry in (real / "dialects").iterdir():
        if entry.name != "v20":
            (overlay / "dialects" / entry.name).symlink_to(entry)
    v20 = overlay / "dialects" / "v20"
    v20.mkdir()
    for entry in (real / "dialects" / "v20").iterdir():
        (v20 / entry.name).symlink_to(entry)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    r = subprocess.run([sys.executable, "-m", "mavlink_dialect", "--install", str(v20)],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    assert Path(r.stdout.strip()) == v20 / "bounded_attitude.py"
    lines = _dump(flight_log[0], "--dialect", "bounded_attitude", "--types",
                  "BA_CONTROLLER_STATUS", env=env)
    assert any("BA_CONTROLLER_STATUS" in line and "lyapunov_w" in line for line in lines)
