"""Ground-station tools side by side on one vehicle (issue 12, item 7).

A QGroundControl-like client owns the ground-station port the autopilot sends to; `gcs
record` and `gcs watch` reach the same autopilot with ``--connect udpout:`` (its own GCS
port, PX4's 18570), as MAVProxy and QGroundControl share a PX4 SITL.  All three receive
telemetry at once.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from live_stack import LiveStack
from support import one_line_error, run_module

from mavlink_dialect import mavlink as M
from mavlink_dialect.tlog import read_tlog

pytestmark = pytest.mark.timeout(90)


def test_watch_and_record_run_beside_a_ground_station_on_its_port(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as qgc:
        qgc.bind(("127.0.0.1", 0))
        qgc.settimeout(0.2)
        stack = LiveStack(tmp_path / "log", gcs_port=qgc.getsockname()[1])
        try:
            out = f"udpout:127.0.0.1:{stack.gcs_local_port()}"
            tlog = tmp_path / "side.tlog"
            record = subprocess.Popen(
                [sys.executable, "-m", "gcs", "record", str(tlog), "--connect", out,
                 "--duration", "4", "--timeout", "20"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            try:
                watch = run_module("gcs", "watch", "--connect", out, "--once", "--timeout",
                                   "20", timeout_s=60)
                parser = M.MAVLink(None)
                seen: set[str] = set()
                deadline = time.monotonic() + 3.0
                while time.monotonic() < deadline:  # the port's owner still gets everything
                    try:
                        data = qgc.recv(65536)
                    except TimeoutError:
                        continue
                    seen |= {m.get_type() for m in parser.parse_buffer(data) or []}
            finally:
                r_out, r_err = record.communicate(timeout=60)
        finally:
            stack.close()
    assert watch.returncode == 0, watch.stderr
    assert "STABILIZED" in watch.stdout
    assert record.returncode == 0, r_err
    kinds = {rec.msg.get_type() for rec in read_tlog(tlog)}
    assert {"HEARTBEAT", "ATTITUDE_QUATERNION"} <= kinds
    assert {"HEARTBEAT", "ATTITUDE_QUATERNION"} <= seen


def test_udpout_needs_a_port_and_other_schemes_are_refused() -> None:
    for url, text in (("udpout:127.0.0.1:0", "udpout needs the vehicle's port"),
                      ("tcp:127.0.0.1:5760", "must be a udp: address")):
        r = run_module("gcs", "watch", "--connect", url, "--once", "--timeout", "1")
        assert r.returncode == 2, r.stderr
        assert text in one_line_error(r)
