"""MAVLink 2 over UDP as PX4 does it: a local port, a default remote and every peer heard.

A :class:`UdpLink` is a :class:`~mavlink_dialect.links.BatchedLink` (the frames sent within
one event-loop callback leave in one datagram per peer) whose received datagrams are parsed
by one :class:`~mavlink_dialect.fastcodec.StreamParser` per sender, with the received work
bounded (size, frames per datagram, garbage per second from non-peers).  Signing as on every
link (:mod:`mavlink_dialect.links`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import time
from collections.abc import Callable
from typing import Any

from mavlink_dialect import fastcodec
from mavlink_dialect.links import Address, BatchedLink, MessageHandler, make_codec
from mavlink_dialect.signing import DROP, LIVENESS, LinkSigning

log = logging.getLogger("mavlink_dialect.udp_link")

#: A UDP peer that has sent nothing for this long (s) is dropped (the default remote stays).
PEER_TIMEOUT_S = 10.0
#: Receive buffer asked of the kernel for UDP links (the kernel may grant less).
RECEIVE_BUFFER_BYTES = 1 << 20
#: Frames are gathered into datagrams of at most this size (below a 1500-byte MTU).
DATAGRAM_MAX_BYTES = 1400
#: A received datagram longer than this (bytes) is dropped unparsed (a flood of big
#: datagrams costs a length check each); frames of other stations fit many times over.
MAX_RECEIVED_DATAGRAM_BYTES = 4096
#: Frames delivered per datagram at most (the rest are dropped and counted).
MAX_FRAMES_PER_DATAGRAM = 128
#: Garbage (bytes that are no valid frame) a UDP link parses per second from senders that
#: are not peers; beyond it their datagrams are dropped unparsed until the next second
#: (parsing garbage costs about 0.25 us a byte: this bounds it near 1% of one core).
GARBAGE_BUDGET_BYTES_PER_S = 32768


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        self.link._datagram(data, (addr[0], addr[1]))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable for a peer that is not listening (yet): not an error.
        return


class UdpLink(BatchedLink):
    """MAVLink over UDP as PX4 does it: a local port, a default remote, and every peer heard.

    Messages go to the default remote (if any) and to every peer heard in the last
    :data:`PEER_TIMEOUT_S` seconds, so several ground stations can share one link and a
    ground station on another port is answered where it listens.  A sender becomes a peer
    by a HEARTBEAT that passed the CRC (and the signature check, when signing); until then
    it gets only the direct answers to what it sends (:meth:`send_frame_to`), never the
    streams.  Frames sent within one event-loop callback go out together in one datagram
    per peer (a :class:`~mavlink_dialect.links.BatchedLink`), up to :data:`DATAGRAM_MAX_BYTES`.

    Received work is bounded: datagrams above :data:`MAX_RECEIVED_DATAGRAM_BYTES` are
    dropped unparsed, at most :data:`MAX_FRAMES_PER_DATAGRAM` frames of one are delivered,
    and non-peers' garbage is parsed up to :data:`GARBAGE_BUDGET_BYTES_PER_S`.
    """

    max_batch_bytes = DATAGRAM_MAX_BYTES

    def __init__(
        self, name: str, system_id: int, component_id: int, on_message: MessageHandler,
        *, local: Address, remote: Address | None = None, signing: LinkSigning | None = None,
    ) -> None:
        super().__init__(name, system_id, component_id, signing)
        self.local = local
        self.remote = remote
        self._on_message = on_message
        self._parsers: dict[Address, Any] = {}
        self._seen: dict[Address, float] = {}
        self._transport: asyncio.DatagramTransport | None = None
        self._system_id = system_id
        self._component_id = component_id
        self._garbage_window_s = 0.0
        self._garbage_bytes = 0
        #: Called as ``(link, address)`` when a sender becomes a peer (the autopilot greets it).
        self.on_new_peer: Callable[[UdpLink, Address], None] | None = None

    async def open(self, sock: socket.socket | None = None) -> UdpLink:
        """Bind the local port, or take ``sock``, bound already (held with no gap: ``gcs fly``)."""
        loop = asyncio.get_running_loop()
        where: dict[str, Any] = {"local_addr": self.local} if sock is None else {"sock": sock}
        transport, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(self), **where)
        self._transport = transport
        sock = transport.get_extra_info("socket")
        if sock is not None:  # room for bursts (lockstep runs many times faster than real time)
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        host, port = transport.get_extra_info("sockname")[:2]
        self.local = (host, port)
        return self

    def _datagram(self, data: bytes, addr: Address) -> None:
        dropped = self.dropped
        if len(data) > MAX_RECEIVED_DATAGRAM_BYTES:
            dropped["oversize"] += 1
            return
        peer = addr in self._seen or addr == self.remote
        if not peer and self._garbage_bytes > GARBAGE_BUDGET_BYTES_PER_S:
            now = time.monotonic()
            if now - self._garbage_window_s < 1.0:
                dropped["throttled"] += 1
                return
            self._garbage_window_s, self._garbage_bytes = now, 0
        parser = self._parsers.get(addr)
        if parser is None:
            parser = self._parsers[addr] = fastcodec.StreamParser(
                make_codec(self._system_id, self._component_id))
        msgs = parser.parse(data)
        if not msgs:
            return
        if len(msgs) > MAX_FRAMES_PER_DATAGRAM:
            dropped["too_many"] += len(msgs) - MAX_FRAMES_PER_DATAGRAM
            del msgs[MAX_FRAMES_PER_DATAGRAM:]
        signing = self.signing
        for msg in msgs:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                dropped["bad_data"] += 1
                if not peer:
                    self._count_garbage(len(msg.get_msgbuf()))
                continue
            verdict = 0 if signing is None else signing.check(msg)
            if verdict == DROP:
                continue
            if verdict != LIVENESS and (peer or kind == "HEARTBEAT") \
                    and msg.get_msgId() >= 0:  # a CRC-checked frame (not UNKNOWN_*)
                greet = addr not in self._seen and self.on_new_peer is not None
                self._seen[addr] = time.monotonic()
                peer = True
            else:
                greet = False
            self.received += 1
            try:
                if greet:
                    self.on_new_peer(self, addr)  # type: ignore[misc]
                self._on_message(msg, self, addr)
            except Exception:  # a bad handler must not close the socket
                log.exception("handler failed on %s from %s", kind, addr)

    def _count_garbage(self, n: int) -> None:
        """Add ``n`` bytes to this second's garbage (from senders that are not peers)."""
        now = time.monotonic()
        if now - self._garbage_window_s >= 1.0:
            self._garbage_window_s, self._garbage_bytes = now, 0
        self._garbage_bytes += n

    def peers(self) -> list[Address]:
        """Where messages go: the default remote and every peer heard recently."""
        now = time.monotonic()
        stale = [a for a, t in self._seen.items() if now - t > PEER_TIMEOUT_S]
        for addr in stale:
            del self._seen[addr]
            self._parsers.pop(addr, None)
        if len(self._parsers) > 4 * len(self._seen) + 64:  # senders of nothing valid
            self._parsers = {a: p for a, p in self._parsers.items() if a in self._seen}
        out = list(self._seen)
        if self.remote is not None and self.remote not in self._seen:
            out.append(self.remote)
        return out

    @property
    def connected(self) -> bool:
        """True when the socket is bound and there is at least one peer."""
        return self._transport is not None and bool(self.peers())

    def send_batch(self, frames: list[bytes]) -> None:
        """One datagram of the frames to every peer (dropped while the socket is closed)."""
        transport = self._transport
        if transport is None:
            return
        self.sent += len(frames)
        data = b"".join(frames)
        for addr in self.peers():
            transport.sendto(data, addr)

    def send_to(self, msg: Any, address: Address | None) -> None:
        """Send to one peer only (a reply), or to all when ``address`` is None."""
        if address is None:
            self.send(msg)
        else:
            self.send_frame_to(self.encode(msg), address)

    def send_frame_to(self, frame: bytes, address: Address) -> None:
        """Send an encoded frame to one peer, now (after what is queued for everyone)."""
        if self._transport is None:
            return
        self.flush()
        self._transport.sendto(frame, address)
        self.sent += 1

    def close(self) -> None:
        """Send what is queued, then close the socket."""
        self.flush()
        if self._transport is not None:
            self._transport.close()
            self._transport = None
