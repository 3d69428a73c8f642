"""A garbage flood of the GCS port does not stop control (defect 10), on a real-time stack."""

from __future__ import annotations

import os
import socket
import threading
import time
from typing import Any

import pytest

import mavlink_dialect
from mavlink_dialect import mavlink as M

pytestmark = pytest.mark.timeout(90)


def _conn(url: str) -> Any:
    mavlink_dialect.install_as_pymavlink_dialect()
    from pymavlink import mavutil

    return mavutil.mavlink_connection(url, dialect=mavlink_dialect.DIALECT_NAME,
                                      source_system=255, source_component=190)


def _flood(port: int, seconds: float, per_s: int) -> None:
    """``per_s`` 60 KB and ``per_s`` 4 KB random datagrams a second for ``seconds``."""
    big, small = os.urandom(60_000), os.urandom(4000)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        t0 = time.monotonic()
        for k in range(int(seconds * per_s)):
            for data in (big, small):
                try:
                    s.sendto(data, ("127.0.0.1", port))
                except OSError:  # a full socket buffer: the kernel drops, as it would
                    pass
            time.sleep(max(0.0, t0 + (k + 1) / per_s - time.monotonic()))


def test_a_garbage_flood_neither_stops_control_nor_silences_the_vehicle(
        realtime_stack: Any) -> None:
    stack = realtime_stack()
    conn = _conn(f"udpin:127.0.0.1:{stack.gcs_port}")
    try:
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
        flood = threading.Thread(target=_flood, args=(stack.gcs_local_port(), 3.0, 100))
        flood.start()
        texts: list[str] = []
        statuses = 0  # BA_CONTROLLER_STATUS (10 Hz on the GCS link): the control steps go on
        while flood.is_alive():
            msg = conn.recv_match(type=["STATUSTEXT", "BA_CONTROLLER_STATUS"], blocking=True,
                                  timeout=0.2)
            if msg is not None and msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            elif msg is not None:
                statuses += 1
        flood.join()
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            msg = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
            if msg is not None:
                texts.append(msg.text)
        # Control went on through the flood (30 statuses in 3 s; a third allows a busy host).
        # Whether a host this busy also stalls for 3 periods is a real-time figure, measured by
        # bench/bench_flood.py (0 watchdog trips under 200 x 60 KB/s), not asserted here: a
        # trip may happen (CI saw one, the test suite beside it), but it must clear by itself.
        assert statuses >= 10, (statuses, texts)
        trips = [i for i, t in enumerate(texts) if "no sample" in t]
        assert all(any("samples resumed" in t for t in texts[i:]) for i in trips), texts
        ack = None
        for attempt in range(5):
            conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, attempt,
                                       M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
            if ack is not None:
                break
        assert ack is not None and ack.command == M.MAV_CMD_REQUEST_MESSAGE
    finally:
        conn.close()
