"""On a terminal the long gcs runs show their progress (issue 12, item 8).

``gcs record``: frames, vehicle time and its real-time factor; ``gcs fly --realtime``:
simulated time flown and the real-time factor.  stderr is a pseudo-terminal here.
"""

from __future__ import annotations

import os
import pty
import re
import subprocess
import sys
from pathlib import Path

import pytest
from live_stack import LiveStack

pytestmark = pytest.mark.timeout(90)


def run_on_a_terminal(*args: str) -> tuple[subprocess.CompletedProcess[str], list[str]]:
    """``python -m gcs args`` with stderr on a pseudo-terminal: the result, the status lines."""
    master, slave = pty.openpty()
    try:
        r = subprocess.run([sys.executable, "-m", "gcs", *args], stdout=subprocess.PIPE,
                           stderr=slave, text=True, timeout=90)
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # the other end is closed and drained
                break
            if not data:
                break
            chunks.append(data)
    finally:
        os.close(master)
    shown = b"".join(chunks).decode(errors="replace")
    return r, [line for line in re.split(r"\r|\n", shown) if line.strip()]


def test_record_on_a_terminal_shows_the_vehicle_time_and_its_rate(tmp_path: Path) -> None:
    stack = LiveStack(lockstep=True)
    try:
        r, shown = run_on_a_terminal("record", str(tmp_path / "o.tlog"), *stack.connect,
                                     "--duration", "3")
    finally:
        stack.close()
    assert r.returncode == 0, r.stdout
    lines = [line for line in shown if "recording" in line]
    assert len(lines) >= 2, shown  # rewritten about once a second
    last = re.search(r"recording +([\d.]+) s: (\d+) frames; vehicle time ([\d.]+) s "
                     r"\(([\d.]+)x real time\)", lines[-1])
    assert last is not None, lines[-1]
    assert int(last.group(2)) > 0 and float(last.group(4)) > 1.0  # lockstep: faster
    assert "recorded" in r.stdout and "recording" not in r.stdout


def test_a_real_time_flight_on_a_terminal_shows_its_progress() -> None:
    r, shown = run_on_a_terminal("fly", "paper-stabilization", "--realtime", "--duration", "3",
                                 "--json", "-")
    assert r.returncode == 0, shown
    lines = [line for line in shown if "simulated" in line]
    assert len(lines) >= 2, shown
    flown = [float(re.search(r"([\d.]+) of 3 s simulated, ([\d.]+)x real time", line)
                   .group(1)) for line in lines]  # type: ignore[union-attr]
    assert flown == sorted(flown) and flown[-1] > 1.0
    assert r.stdout.lstrip().startswith("{")  # the summary alone on stdout
