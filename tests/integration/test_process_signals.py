"""Launchers leave no child behind (defect 12): ``gcs fly`` and ``sitl fleet`` under signals.

Each launcher runs in its own session (``setsid``, so that only it gets the signal, as with
``kill PID`` from another terminal); its children are found in ``/proc`` by parent pid.
SIGTERM and SIGHUP stop it cleanly (children first, then its own exit); SIGKILL cannot be
handled, and the children still go (``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import free_tcp_port

START_TIMEOUT_S = 60.0
GONE_TIMEOUT_S = 30.0


def _stat(pid: int) -> list[str] | None:
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()  # "pid (comm) state ppid ..."


def children_of(pid: int) -> dict[int, str]:
    """Live children of ``pid``: their pid and command line."""
    out = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            stat = _stat(int(entry))
            if stat is not None and int(stat[1]) == pid and stat[0] != "Z":
                with contextlib.suppress(OSError):
                    raw = Path(f"/proc/{entry}/cmdline").read_bytes()
                    out[int(entry)] = raw.replace(b"\0", b" ").decode(errors="replace")
    return out


def alive(pids: dict[int, str]) -> dict[int, str]:
    """Those of ``pids`` still running the same command (a zombie is dead)."""
    out = {}
    for pid, cmd in pids.items():
        stat = _stat(pid)
        with contextlib.suppress(OSError):
            if stat is not None and stat[0] != "Z" and Path(
                    f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(
                    errors="replace") == cmd:
                out[pid] = cmd
    return out


def wait_gone(pids: dict[int, str], timeout_s: float = GONE_TIMEOUT_S) -> dict[int, str]:
    deadline = time.monotonic() + timeout_s
    left = alive(pids)
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = alive(pids)
    return left


def wait_children(proc: subprocess.Popen[bytes], needles: list[str]) -> dict[int, str]:
    """The launcher's children, once one runs each of ``needles`` (each a command part)."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        kids = children_of(proc.pid)
        if all(sum(n in cmd for cmd in kids.values()) >= 1 for n in needles):
            return kids
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            raise AssertionError(f"the launcher exited with code {proc.returncode}: {err}")
        assert time.monotonic() < deadline, f"children not started: {kids}"
        time.sleep(0.1)


def launch(args: list[str], tmp_path: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, *args], cwd=tmp_path, start_new_session=True,
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)


FLY = ["-m", "gcs", "fly", "paper-disturbance", "--realtime", "--duration", "120"]


@pytest.mark.timeout(180)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_gcs_fly_stops_its_children_on_a_signal(sig: int, tmp_path: Path, launched: list) -> None:
    proc = launch(FLY, tmp_path)
    kids = wait_children(proc, ["sitl serve", "-m autopilot"])
    launched.append((proc, kids))
    assert len(kids) == 2, kids
    time.sleep(1.0)  # flying, or about to
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60.0)
    assert alive(kids) == {}, f"left running after {signal.Signals(sig).name}: {kids}"
    text = err.decode(errors="replace")
    assert "Traceback" not in text, text
    assert proc.returncode == 128 + sig, text
    said = "interrupted" if sig == signal.SIGINT else f"stopped by {signal.Signals(sig).name}"
    assert f"gcs fly: {said}" in text, text


@pytest.mark.timeout(180)
@pytest.mark.parametrize("fork", ["1", "0"])  # forked children (sitl/forked.py) or spawned
def test_gcs_fly_killed_leaves_no_orphan(fork: str, tmp_path: Path, launched: list,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BA_FORK_START", fork)
    proc = launch(FLY, tmp_path)
    kids = wait_children(proc, ["sitl serve", "-m autopilot"])
    launched.append((proc, kids))
    proc.kill()
    proc.wait(30.0)
    assert wait_gone(kids) == {}, "orphans left after SIGKILL"


def fleet_args(port: int) -> list[str]:
    return ["-m", "sitl", "fleet", "--count", "2", "--router", "--no-log",
            "--zenoh-connect", f"tcp/127.0.0.1:{port}"]


@pytest.mark.timeout(180)
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sitl_fleet_stops_its_children_on_a_signal(sig: int, tmp_path: Path,
                                                   launched: list) -> None:
    proc = launch(fleet_args(free_tcp_port()), tmp_path)
    kids = wait_children(proc, ["gcs router", "sitl serve", "-m autopilot"])
    launched.append((proc, kids))
    deadline = time.monotonic() + START_TIMEOUT_S
    while len(kids) < 4:  # the router, the simulator (sitl serve --vehicles 2), 2 autopilots
        assert time.monotonic() < deadline, f"not all children started: {kids}"
        time.sleep(0.1)
        kids = children_of(proc.pid)
        launched[-1] = (proc, kids)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60.0)
    assert alive(kids) == {}, f"left running after {signal.Signals(sig).name}: {kids}"
    text = err.decode(errors="replace")
    assert "Traceback" not in text, text
    assert proc.returncode == 0, text


@pytest.mark.timeout(180)
def test_sitl_fleet_killed_leaves_no_orphan(tmp_path: Path, launched: list) -> None:
    proc = launch(fleet_args(free_tcp_port()), tmp_path)
    kids = wait_children(proc, ["gcs router", "sitl serve", "-m autopilot"])
    launched.append((proc, kids))
    deadline = time.monotonic() + START_TIMEOUT_S
    while len(kids) < 4:
        assert time.monotonic() < deadline, f"not all children started: {kids}"
        time.sleep(0.1)
        kids = children_of(proc.pid)
        launched[-1] = (proc, kids)
    proc.kill()
    proc.wait(30.0)
    assert wait_gone(kids) == {}, "orphans left after SIGKILL"
