"""A ground station for lockstep stacks, driven on the simulated time it hears.

A reader thread keeps the simulated time (HIL_STATE_QUATERNION, asked for every loop), every
other message with the simulated time it was heard at, and the STATUSTEXTs (chunks joined);
it sends a GCS HEARTBEAT every second of wall time.  Waits are bounded by a wall-clock
failsafe (:data:`WAIT_S`), never a speed assertion.  Subclasses add what they stream in
:meth:`LockstepStation.on_truth`.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

from live_stack import LiveStack

from mavlink_dialect import mavlink as _M
from mavlink_dialect.links import make_codec
from mavlink_dialect.params_wire import ParamType, encode_wire
from mavlink_dialect.statustext import StatusTextAssembler

WAIT_S = 40.0
RECEIVE_BUFFER_BYTES = 4 << 20  # a loaded machine dropped datagrams with the default


class LockstepStation:
    """The station on ``port`` (the stack's GCS port); see the module docstring."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.02)
        self.codec = make_codec(255, 190)
        self.peer: tuple[str, int] | None = None
        self.t_us = -1
        self.heard: list[tuple[int, Any]] = []  # (simulated time, message), truth excluded
        self.texts: list[str] = []
        self.text_us: list[int] = []  # the simulated time each text was heard at
        self._assembler = StatusTextAssembler()
        self._beat = 0.0
        self._lock = threading.Lock()
        self._changed = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        self.wait(lambda: self.peer, "a HEARTBEAT")
        ack = self.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL,
                           _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 1000)
        assert ack.result == _M.MAV_RESULT_ACCEPTED

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.peer is not None and time.monotonic() >= self._beat:
                self.send(_M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
                self._beat = time.monotonic() + 1.0
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            with self._changed:
                for msg in self.codec.parse_buffer(data) or ():
                    if self.peer is None and msg.get_type() == "HEARTBEAT":
                        self.peer = addr
                    self._take(msg)
                self._changed.notify_all()

    def _take(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            self.t_us = int(msg.time_usec)
            self.on_truth(msg)
            return
        self.heard.append((self.t_us, msg))
        if kind == "STATUSTEXT" and (got := self._assembler.add(msg)) is not None:
            self.texts.append(got[1])
            self.text_us.append(self.t_us)

    def on_truth(self, msg: Any) -> None:
        """Each HIL_STATE_QUATERNION (the reader thread; :attr:`t_us` is its time)."""

    def send(self, msg: Any) -> None:
        """Send to the vehicle (any thread)."""
        assert self.peer is not None
        with self._lock:
            self.sock.sendto(msg.pack(self.codec), self.peer)

    def close(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()

    def wait(self, cond: Callable[[], Any], what: str) -> Any:
        """``cond()`` once it is true; AssertionError after :data:`WAIT_S` of wall time."""
        deadline = time.monotonic() + WAIT_S
        with self._changed:
            while not (got := cond()):
                assert time.monotonic() < deadline, f"no {what} within {WAIT_S} s"
                self._changed.wait(0.1)
            return got

    def sleep_sim(self, seconds: float) -> int:
        """Wait for ``seconds`` of simulated time; returns the time then (us)."""
        end = self.wait(lambda: self.t_us if self.t_us >= 0 else None, "truth") \
            + round(seconds * 1e6)
        self.wait(lambda: self.t_us >= end, f"simulated time {end} us")
        return self.t_us

    def find(self, kind: str, start: int, pred: Callable[[Any], bool] = lambda m: True,
             ) -> tuple[int, Any]:
        """The first ``kind`` message from index ``start`` of :attr:`heard` that matches."""
        def look() -> tuple[int, Any] | None:
            return next(((t, m) for t, m in self.heard[start:]
                         if m.get_type() == kind and pred(m)), None)
        return self.wait(look, kind)

    def command(self, command: int, *params: float) -> Any:
        """COMMAND_LONG; its COMMAND_ACK."""
        start = len(self.heard)
        p = [*(float(x) for x in params), *[0.0] * 7][:7]
        self.send(_M.MAVLink_command_long_message(1, 1, command, 0, *p))
        return self.find("COMMAND_ACK", start, lambda m: m.command == command)[1]

    def text_after(self, start_us: int, words: str) -> int:
        """The simulated time of the first text with ``words`` heard at or after ``start_us``."""
        return self.wait(lambda: next((t for t, s in zip(self.text_us, self.texts, strict=False)
                                       if t >= start_us and words in s), None), repr(words))

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET of a REAL32 parameter; waits for its echo."""
        start = len(self.heard)
        self.send(_M.MAVLink_param_set_message(1, 1, name.encode(), value,
                                               _M.MAV_PARAM_TYPE_REAL32))
        self.find("PARAM_VALUE", start, lambda m: m.param_id == name)

    def set_int_param(self, name: str, value: int) -> None:
        """An INT32 parameter, as QGroundControl sends it (the int's bytes in the float)."""
        start = len(self.heard)
        self.send(_M.MAVLink_param_set_message(
            1, 1, name.encode(), encode_wire(value, ParamType.INT32), _M.MAV_PARAM_TYPE_INT32))
        self.find("PARAM_VALUE", start, lambda m: m.param_id == name)

    def get_param(self, name: str) -> float:
        """PARAM_REQUEST_READ; the value (as on the wire)."""
        start = len(self.heard)
        self.send(_M.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
        return float(self.find("PARAM_VALUE", start, lambda m: m.param_id == name)[1]
                     .param_value)


S = TypeVar("S", bound=LockstepStation)


def lockstep_stack(log_dir: Path, station_type: type[S], **stack_args: Any
                   ) -> Iterator[tuple[LiveStack, S]]:
    """A lockstep :class:`LiveStack` and a ``station_type`` on its GCS port, for a fixture's
    ``yield from``: both closed after (the station first)."""
    live = LiveStack(log_dir, lockstep=True, **stack_args)
    station: S | None = None
    try:
        station = station_type(live.gcs_port)
        yield live, station
    finally:
        if station is not None:
            station.close()
        live.close()
