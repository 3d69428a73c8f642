"""The shared fixtures of ``tests/conftest.py`` do what they say (real ports, processes)."""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from support import one_line_error, stop_process

from mavlink_dialect import mavlink
from mavlink_dialect.links import make_codec


def test_free_ports_can_be_bound(free_udp_port: int, free_tcp_port: int) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", free_udp_port))
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as tcp:
        tcp.bind(("127.0.0.1", free_tcp_port))


def test_run_module_and_one_line_error(run_module: Callable[..., Any]) -> None:
    r = run_module("sitl", "simulate", "no-such-scenario")
    assert r.returncode == 2
    assert "no-such-scenario" in one_line_error(r)
    r = run_module("json.tool", stdin_text='{"a": 1}')
    assert r.returncode == 0 and r.stdout.split() == ["{", '"a":', "1", "}"]


def test_stop_process_kills_what_ignores_sigterm() -> None:
    code = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); " \
           "print('ready', flush=True); time.sleep(60)"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    assert stop_process(proc, timeout_s=0.5) == -9
    proc.stdout.close()


_CHILDREN: list[subprocess.Popen[Any]] = []


def test_child_process_is_running_in_the_test(
    child_process: Callable[..., subprocess.Popen[Any]]
) -> None:
    proc = child_process([sys.executable, "-c", "import time; time.sleep(60)"])
    _CHILDREN.append(proc)
    assert proc.poll() is None


def test_child_process_was_stopped_after_the_test() -> None:
    if not _CHILDREN:
        pytest.skip("checks what the previous test started: run the two together")
    assert _CHILDREN[0].poll() == -15  # SIGTERM


@pytest.mark.timeout(60)
def test_realtime_stack_serves_a_ground_station(
    realtime_stack: Callable[..., Any], tmp_path: Path
) -> None:
    stack = realtime_stack(tmp_path)
    assert stack.connect == ["--connect", f"udp:127.0.0.1:{stack.gcs_port}", "--timeout", "10"]
    port = stack.gcs_local_port()
    codec = make_codec(255, 190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", stack.gcs_port))
        gcs.settimeout(10.0)
        gcs.sendto(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(codec),
                   ("127.0.0.1", port))
        kinds = set()
        while "HEARTBEAT" not in kinds:
            data, _ = gcs.recvfrom(65536)
            kinds |= {m.get_type() for m in codec.parse_buffer(data) or []}
    assert any(r.msg.get_type() == "HEARTBEAT" for r in stack.log())
    stack.close()
    stack.close()  # idempotent; the session teardown closes it once more
    assert stack.closed
