"""MAVLink over shared memory between ``sitl serve --shm NAME`` and ``autopilot --sim shm:NAME``.

The bytes are those a TCP link carries (same frames, same sequence numbers), through the two
rings of :mod:`mavlink_dialect.shm_ring` in the file ``/dev/shm/NAME``
(:class:`~mavlink_dialect.shm_segment.ShmSegment`, made by the simulator, removed at its
exit).  Beside it, a Unix stream socket in the abstract namespace, ``@ba-shm:NAME``
(:func:`~mavlink_dialect.shm_segment.control_address`), carries the connection's life and
the doorbells:

- The simulator binds it (bound: no other simulator has NAME; a segment file left by a
  simulator that was killed is then taken over, with a line on stderr) and listens; an
  autopilot connects (and retries until it is there, as over TCP).
- The simulator answers a connection it serves with one byte ``A``, after resetting the
  rings; only then does the autopilot map the segment.  A connection it refuses gets, on
  the socket itself, the STATUSTEXT a refused TCP connection gets, then the close: the
  autopilot handles both exactly as over TCP.
- A dead peer is seen at once: its end of the socket closes with the process.
- Doorbells: a reader with nothing to read spins :data:`SPIN_S` on its ring, then sets its
  flag and sleeps in the event loop; the writer that finds the flag set writes one byte
  to the socket.  While both sides are busy, a step makes no system call of its own.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import struct
import time
from collections.abc import Callable
from typing import Any

from mavlink_dialect import fastcodec
from mavlink_dialect.links import Address, MessageHandler, StreamLink, make_codec
from mavlink_dialect.shm_ring import ByteRing
from mavlink_dialect.shm_segment import ShmError, ShmSegment
from mavlink_dialect.signing import LinkSigning
from mavlink_dialect.spin_gate import CAUGHT, SpinGate

log = logging.getLogger("mavlink_dialect.shm_link")

SPIN_S = 200e-6
"""A reader that just sent (and so awaits an answer) looks at its ring for this long (s)
before it sleeps on the doorbell.  A lockstep answer takes the peer's step, 50-150 us of
Python; a wake-up costs far more than the look: the write that wakes a sleeping peer took
about 200 us of the writer's time on this 2-core VM (cProfile of ``bench_loop``, over TCP
and over the doorbell alike), besides the sleeper's scheduler latency.  Between two looks
the spinner yields its core (``sched_yield``, made only while there is nothing to read):
when the peer shares that core it runs at once, not at the end of the spinner's time
slice.  :class:`~mavlink_dialect.spin_gate.SpinGate` stops the spin where it does not pay."""
LOST_S = 200e-6
"""A spin whose yield came back this much later (s) ends: another process had the core for
a time slice, and the blocking wait (woken first by the scheduler) takes over."""


ACCEPT = b"A"
"""The simulator's first byte on a connection it serves (the rings are reset)."""
DOORBELL = b"!"
"""Any later byte on the socket: data is waiting in a ring (or room was made in one)."""


class ShmLink(StreamLink, asyncio.Protocol):
    """One end of the connection: the control socket's protocol and the rings' reader/writer.

    The interface of :class:`~mavlink_dialect.links.TcpLink` (``on_open``, ``on_message``,
    ``on_close``, :meth:`send_bytes`, :attr:`connected`, :meth:`close`, ...).  ``role``
    "sim": the accepted side, ``on_open`` at the connection, :meth:`accept` to serve it
    (before that, what is sent goes over the socket: a refusal); "autopilot": the
    connecting side, ``on_open`` once the simulator accepted and the segment is mapped.
    Received frames are parsed and handed out within the ring's pump, as they come.
    """

    def __init__(
        self, name: str, system_id: int, component_id: int, on_message: MessageHandler,
        on_close: Callable[[ShmLink], None] | None = None,
        on_open: Callable[[ShmLink], None] | None = None, *,
        shm: str, role: str, segment: ShmSegment | None = None, spin_s: float = SPIN_S,
        signing: LinkSigning | None = None,
    ) -> None:
        super().__init__(name, system_id, component_id, signing)
        if role not in ("sim", "autopilot"):
            raise ValueError(f"role must be 'sim' or 'autopilot', got {role!r}")
        self.shm = shm
        self.role = role
        self.spin_limit_s = spin_s
        """How long the pump spins for an answer (:data:`SPIN_S`; 0 in real time, where the
        answer is not awaited)."""
        self._segment = segment
        self._on_message = on_message
        self._on_close = on_close
        self._on_open = on_open
        self._parser = fastcodec.StreamParser(make_codec(system_id, component_id))
        self._transport: asyncio.Transport | None = None
        self._loop = asyncio.get_running_loop()
        self._closed = self._loop.create_future()
        self._tx: ByteRing | None = None
        self._rx: ByteRing | None = None
        self._queued: list[bytes] = []  # what did not fit in a full ring, in order
        self._queued_b = 0
        self._pump_handle: asyncio.Handle | None = None
        self._expect = False  # something was sent: an answer is on its way, spin for it
        self._pumping = False  # within the pump's delivery (it schedules the next look)
        self.peer: Address | None = None
        self.doorbells = 0  # doorbells rung (the peer slept)
        self.spin_s = 0.0  # wall time spent spinning for answers
        self.spin_cpu_s = 0.0  # CPU time of that spin (the rest went to other processes)
        self.gate = SpinGate()
        self.attach_error: str | None = None
        """Why the autopilot could not map the simulator's segment (the link then closed)."""

    def stats(self) -> str:
        """The doorbells and the spin, for a status line."""
        g = self.gate
        return (f"{self.doorbells} doorbells rung, {g.caught} answers caught by the "
                f"spin ({self.spin_s:.3f} s spinning, {self.spin_cpu_s:.3f} s of CPU; "
                f"{g.missed} spins missed, {g.lost} lost the core, {g.skipped} answers not "
                f"spun for)")

    # ----------------------------------------------------------------- connection
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        """The socket is up: the simulator decides (``on_open``); the autopilot waits."""
        self._transport = transport  # type: ignore[assignment]
        self.peer = (f"shm:{self.shm}", _peer_pid(transport))
        if self.role == "sim" and self._on_open is not None:
            self._on_open(self)

    def accept(self) -> None:
        """The simulator serves this connection: rings reset and taken, ``A`` sent."""
        if self.role != "sim" or self._segment is None or self._transport is None:
            raise RuntimeError("accept() is the simulator's, on an open connection")
        self._segment.reset()
        self._tx, self._rx = self._segment.rings("sim")
        self._transport.write(ACCEPT)

    def data_received(self, data: bytes) -> None:
        """The socket: the accept, a refusal's frames (before it), or doorbells."""
        if self._rx is None:
            if self.role == "autopilot" and data[:1] == ACCEPT:
                if not self._attach():
                    return
                data = data[1:]
            else:
                self.dispatch(data)  # a refusal (frames over the socket) or stray bytes
                return
        self._rx.woken()
        if self._pump_handle is not None:  # looked at now instead
            self._pump_handle.cancel()
        self._pump()

    def _attach(self) -> bool:
        try:
            self._segment = ShmSegment.attach(self.shm)
        except ShmError as exc:
            self.attach_error = str(exc)  # said once by the owner, retried slowly
            self.abort()
            return False
        self._tx, self._rx = self._segment.rings("autopilot")
        if self._on_open is not None:
            self._on_open(self)
        return True

    def connection_lost(self, exc: Exception | None) -> None:
        """The peer is gone (or we closed): deliver what it wrote last, then tell the owner."""
        if self._rx is not None:
            data, _ = self._rx.read()
            if data:
                self.dispatch(data)
        self._transport = None
        self._drop_rings()
        if not self._closed.done():
            self._closed.set_result(None)
        if self._on_close is not None:
            self._on_close(self)

    def _drop_rings(self) -> None:
        if self._pump_handle is not None:
            self._pump_handle.cancel()
            self._pump_handle = None
        for ring in (self._tx, self._rx):
            if ring is not None:
                ring.release()
        self._tx = self._rx = None
        if self._segment is not None and not self._segment.owner:
            self._segment.close()  # the autopilot's mapping; the simulator keeps its own
        self._segment = None if self.role == "autopilot" else self._segment
        self._queued.clear()
        self._queued_b = 0

    # ----------------------------------------------------------------- sending
    def send_bytes(self, frame: bytes) -> None:
        """Write frames to the ring (the doorbell when the peer sleeps).

        Before an accept they go to the socket; dropped silently once closed.
        """
        transport = self._transport
        if transport is None or transport.is_closing():
            return
        self.sent += 1
        tx = self._tx
        if tx is None:
            transport.write(frame)
            return
        if self._queued:
            self._queued.append(frame)
            self._queued_b += len(frame)
            self._flush_queued()
        else:
            wake = tx.try_write(frame)
            if wake is None:
                self._queued.append(frame)
                self._queued_b += len(frame)
            elif wake:
                self._ring()
        self._expect = True
        if self._pump_handle is None and not self._pumping:  # else the pump reschedules
            self._pump_handle = self._loop.call_soon(self._pump)

    def _flush_queued(self) -> None:
        """Move what waits in our queue into the ring, as far as it has room."""
        tx = self._tx
        assert tx is not None
        woke = False
        while self._queued:
            wake = tx.try_write(self._queued[0])
            if wake is None:
                break
            woke = woke or wake
            self._queued_b -= len(self._queued.pop(0))
        if woke:
            self._ring()

    def _ring(self) -> None:
        if self._transport is not None:
            self.doorbells += 1
            self._transport.write(DOORBELL)

    # ----------------------------------------------------------------- receiving
    def _pump(self) -> None:
        """Read the ring (spinning :data:`SPIN_S` when an answer is due), hand out its frames.

        Again after the event loop's next turn while data comes, else sleep.
        """
        self._pump_handle = None
        rx = self._rx
        if rx is None:
            return
        if self._queued:
            self._flush_queued()
        data, room = rx.read()
        if not data and self._expect and self.spin_limit_s > 0.0:
            self._expect = False
            if self.gate.open:
                t0, c0 = time.perf_counter(), time.process_time()  # only with no answer yet
                outcome = rx.wait_readable(self.spin_limit_s, pause=os.sched_yield,
                                           lost_s=LOST_S)
                self.spin_s += time.perf_counter() - t0
                self.spin_cpu_s += time.process_time() - c0
                self.gate.spun(outcome)
                if outcome == CAUGHT or rx.readable_b():  # a lost core may have brought it too
                    data, room = rx.read()
            else:
                self.gate.skip()
        if room:  # the peer waits for room in this ring
            self._ring()
        if data:
            self._expect = False
            self._pumping = True
            try:
                self.dispatch(data)  # a step: its send sets _expect
            finally:
                self._pumping = False
            # The next look is queued after what the step queued (the ground stations'
            # datagrams leave before the spin), and the event loop gets its turn first.
            if self._pump_handle is None and self._rx is not None:
                self._pump_handle = self._loop.call_soon(self._pump)
            return
        if not rx.prepare_sleep():  # came meanwhile: the next turn reads it
            self._pump_handle = self._loop.call_soon(self._pump)

    # ----------------------------------------------------------------- state
    @property
    def connected(self) -> bool:
        """True until the connection closes."""
        return self._transport is not None and not self._transport.is_closing()

    @property
    def write_buffer_size(self) -> int:
        """Bytes written and not yet read by the peer (ring and our queue)."""
        tx = self._tx
        return self._queued_b + (tx.capacity_b - tx.free_b() if tx is not None else 0)



def _peer_pid(transport: asyncio.BaseTransport) -> int:
    """The peer's pid (SO_PEERCRED), 0 when unknown."""
    sock: Any = transport.get_extra_info("socket")
    try:
        creds = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        return int(struct.unpack("3i", creds)[0])
    except (AttributeError, OSError):
        return 0
