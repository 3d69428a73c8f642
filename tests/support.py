"""Plain helpers shared by the test modules (the fixtures in ``conftest.py`` wrap them).

Free ports, ``python -m`` runs, one-line CLI errors and stopping child processes: what
several integration and interop modules wrote for themselves.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

from sitl.processes import free_udp_port

__all__ = ["free_tcp_port", "free_udp_port", "one_line_error", "read_fifo", "run_module",
           "stop_process"]

CLI_TIMEOUT_S = 40.0


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def run_module(module: str, *args: str, timeout_s: float = CLI_TIMEOUT_S,
               stdin_text: str | None = None,
               cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """``python -m module args...``, its output captured as text; stdin is /dev/null
    unless ``stdin_text`` is given."""
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True,
                          text=True, timeout=timeout_s, input=stdin_text, cwd=cwd,
                          stdin=None if stdin_text is not None else subprocess.DEVNULL)


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    """The one line a CLI printed on stderr for an error (no traceback)."""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, f"expected a one-line error, got:\n{r.stderr}"
    assert "Traceback" not in r.stderr, r.stderr
    return lines[0]


def stop_process(proc: subprocess.Popen[bytes] | subprocess.Popen[str],
                 timeout_s: float = 10.0) -> int:
    """SIGTERM, wait up to ``timeout_s``, then SIGKILL; returns the exit code."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait(timeout_s)


def read_fifo(fifo: Path, read: Callable[[Path], object],
              deadline_s: float = 10.0) -> tuple[object, BaseException | None]:
    """``read(fifo)`` in a thread: its result or its exception.

    A reader that blocks (opening a FIFO waits for a writer) is freed after ``deadline_s``
    by opening the FIFO for writing, and the test fails: a regression cannot hang the suite.
    """
    out: list[object] = []
    errors: list[BaseException] = []

    def run() -> None:
        try:
            out.append(read(fifo))
        except BaseException as exc:  # noqa: BLE001 - handed to the test thread
            errors.append(exc)

    reader = threading.Thread(target=run, daemon=True)
    reader.start()
    reader.join(deadline_s)
    if reader.is_alive():
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        reader.join(deadline_s)
        raise AssertionError(f"reading a FIFO blocked for {deadline_s} s")
    return (out[0] if out else None), (errors[0] if errors else None)

