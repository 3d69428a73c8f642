"""``autopilot`` says on stderr when it waits for, reaches and loses the simulator (issue 12)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from tests.support import free_tcp_port

WAIT_S = 60.0  # only a failing test waits this long


def _lines(stream: Any) -> list[str]:
    """The lines of ``stream`` as they arrive (a reader thread appends them)."""
    lines: list[str] = []

    def read() -> None:
        for line in stream:
            lines.append(line.rstrip("\n"))

    threading.Thread(target=read, daemon=True).start()
    return lines


def _wait_for(lines: list[str], text: str, count: int = 1) -> None:
    deadline = time.monotonic() + WAIT_S
    while sum(text in line for line in lines) < count:
        assert time.monotonic() < deadline, f"no {text!r} in {lines}"
        time.sleep(0.05)


def test_waiting_connected_and_lost_lines(child_process: Callable[..., subprocess.Popen[Any]],
                                          free_udp_port: int) -> None:
    port = free_tcp_port()
    where = f"tcp:127.0.0.1:{port}"
    ap = child_process([sys.executable, "-m", "autopilot", "--sim", where, "--no-log",
                        "--gcs-port", str(free_udp_port), "--gcs-local-port", "0",
                        "--api-port", str(free_udp_port), "--api-local-port", "0"],
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = _lines(ap.stderr)
    _wait_for(lines, f"autopilot: waiting for the simulator at {where}")
    sim = child_process([sys.executable, "-m", "sitl", "serve", "--port", str(port)],
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(lines, f"autopilot: connected to the simulator at {where}")
    # retried every 0.2 s while the simulator started, said once
    assert sum("waiting" in line for line in lines) == 1, lines
    sim.terminate()
    sim.wait(30)
    _wait_for(lines, f"autopilot: lost the simulator at {where}")
    _wait_for(lines, f"autopilot: waiting for the simulator at {where}", count=2)
    assert ap.poll() is None


def test_a_lockstep_autopilot_on_a_real_time_simulator_is_told_so(
        child_process: Callable[..., subprocess.Popen[Any]], free_udp_port: int) -> None:
    port = free_tcp_port()
    sim = child_process([sys.executable, "-m", "sitl", "serve", "--port", str(port)],
                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    sim_lines = _lines(sim.stderr)
    ap = child_process([sys.executable, "-m", "autopilot", "--lockstep", "--sim",
                        f"tcp:127.0.0.1:{port}", "--no-log",
                        "--gcs-port", str(free_udp_port), "--gcs-local-port", "0",
                        "--api-port", str(free_udp_port), "--api-local-port", "0"],
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = _lines(ap.stderr)
    _wait_for(lines, "simulator: sim: the autopilot runs in lockstep but this simulator runs "
                     "in real time")
    _wait_for(sim_lines, "sitl serve: the autopilot runs in lockstep but this simulator")
    time.sleep(0.5)
    assert sum("runs in lockstep" in line for line in lines) == 1, lines  # said once
    assert ap.poll() is None and sim.poll() is None
