"""A params save that fails is reported to the ground station and retried (issue 10, defect 5).

A real autopilot and simulator; the params file's path is a directory, so ``os.replace``
fails as on a read-only location (chmod does not stop root).
"""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path
from typing import Any

import pytest
from live_stack import LiveStack

from mavlink_dialect import mavlink as M
from mavlink_dialect.links import encode_frame, make_codec
from mavlink_dialect.params_wire import ParamType, encode_wire

WAIT_S = 20.0


class Gcs:
    """A bare MAVLink ground station on the port the autopilot sends to."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.codec = make_codec(255, 190)
        self.rx = make_codec(255, 190)
        self.peer: Any = None
        self.texts: list[str] = []
        self.params: list[Any] = []

    def poll(self, until_s: float) -> None:
        """Read until ``until_s`` (monotonic), keeping STATUSTEXTs and PARAM_VALUEs."""
        while time.monotonic() < until_s:
            try:
                data, self.peer = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for msg in self.rx.parse_buffer(data) or []:
                if msg.get_type() == "STATUSTEXT":
                    self.texts.append(msg.text)
                elif msg.get_type() == "PARAM_VALUE":
                    self.params.append(msg)
            return

    def wait(self, what: str, predicate: Any) -> None:
        deadline = time.monotonic() + WAIT_S
        while not predicate():
            assert time.monotonic() < deadline, f"no {what} in {WAIT_S} s: {self.texts}"
            self.poll(deadline)

    def send(self, msg: Any) -> None:
        self.sock.sendto(encode_frame(self.codec, msg), self.peer)

    def close(self) -> None:
        self.sock.close()


@pytest.mark.timeout(120)
def test_failed_save_is_reported_and_retried(tmp_path: Path, free_udp_port: int) -> None:
    target = tmp_path / "params.json"
    target.mkdir()
    gcs = Gcs(free_udp_port)
    stack = None
    try:
        stack = LiveStack(gcs_port=free_udp_port, autopilot_args=["--params", str(target)])
        gcs.wait("peer", lambda: gcs.peer is not None)
        gcs.send(M.MAVLink_param_set_message(1, 1, b"ATT_KAPPA",
                                             encode_wire(0.06, ParamType.REAL32),
                                             int(ParamType.REAL32)))
        gcs.wait("save failure", lambda: any("params: save failed" in t for t in gcs.texts))
        failed = [t for t in gcs.texts if "params: save failed" in t]
        assert len(failed) == 1 and failed[0].endswith("will retry")
        assert any(abs(p.param_value - 0.06) < 1e-6 for p in gcs.params)
        target.rmdir()  # the location becomes writable: the timer's retry saves
        gcs.wait("save after the retry", lambda: any("params: saved" in t for t in gcs.texts))
        assert json.loads(target.read_text()) == {"ATT_KAPPA": 0.06}
        assert len([t for t in gcs.texts if "save failed" in t]) == 1
        assert stack.stack.autopilot is not None
        assert not [line for line in stack.stack.autopilot.tail if "Traceback" in line]
    finally:
        if stack is not None:
            stack.close()
        gcs.close()
