"""``gcs record`` on a terminal shows its progress: frames, vehicle time, real-time factor."""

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


def test_record_on_a_terminal_shows_the_vehicle_time_and_its_rate(tmp_path: Path) -> None:
    stack = LiveStack(lockstep=True)
    master, slave = pty.openpty()
    try:
        r = subprocess.run([sys.executable, "-m", "gcs", "record", str(tmp_path / "o.tlog"),
                            *stack.connect, "--duration", "3"],
                           stdout=subprocess.PIPE, stderr=slave, text=True, timeout=60)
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
        stack.close()
    assert r.returncode == 0, r.stdout
    shown = b"".join(chunks).decode(errors="replace")
    lines = [line for line in re.split(r"\r|\n", shown) if "recording" in line]
    assert len(lines) >= 2, shown  # rewritten about once a second
    last = re.search(r"recording +([\d.]+) s: (\d+) frames; vehicle time ([\d.]+) s "
                     r"\(([\d.]+)x real time\)", lines[-1])
    assert last is not None, lines[-1]
    assert int(last.group(2)) > 0 and float(last.group(4)) > 1.0  # lockstep: faster
    assert "recorded" in r.stdout and "recording" not in r.stdout
