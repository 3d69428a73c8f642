"""MAVLink 2 over asyncio: a TCP stream link and a UDP link with a set of peers.

Frames are parsed by :class:`~mavlink_dialect.fastcodec.StreamParser` (pymavlink's parser
of our dialect, the hot messages by the fast codec), never by polling: the sockets are
asyncio transports and every decoded message is handed to the caller as it arrives.  Each
link owns one ``MAVLink`` object for its sequence numbers and one parser per peer stream.

With a :class:`~mavlink_dialect.signing.LinkSigning` (``signing=``), every frame sent is
signed and every frame received is checked (:mod:`mavlink_dialect.signing`): unsigned,
badly signed and replayed frames are dropped and counted in ``link.dropped``.  Without
one, frames are encoded and parsed exactly as before.

In a lockstep exchange (writes less than 2 ms apart, the process's only TCP link) a
:class:`TcpLink` waits for the answer to its write with a bounded spin reading its socket
instead of the event loop's wake-up (:mod:`mavlink_dialect.reply_spin`; ``reply_spin_s=0``
or ``BA_TCP_SPIN_US=0`` turn it off): the bytes and their order are the same.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import sys
import time
from collections.abc import Callable
from typing import Any

from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.endpoints import parse_endpoint as parse_endpoint  # re-exported
from mavlink_dialect.reply_spin import SPIN_S, ReplySpin
from mavlink_dialect.signing import DROP, LIVENESS, LinkSigning

log = logging.getLogger("mavlink_dialect.links")

Address = tuple[str, int]
MessageHandler = Callable[[Any, "Link", Address | None], None]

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


def encode_frame(codec: Any, msg: Any) -> bytes:
    """Pack ``msg`` with ``codec``, sequence number advanced (:func:`fastcodec.encode`)."""
    return fastcodec.encode(codec, msg)


def make_codec(system_id: int, component_id: int) -> Any:
    """A pymavlink ``MAVLink`` object of our dialect, MAVLink 2, robust parsing on."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


class Link:
    """Common part of the links: encoding with our system and component id."""

    name: str

    def __init__(self, name: str, system_id: int, component_id: int,
                 signing: LinkSigning | None = None) -> None:
        self.name = name
        self.codec = make_codec(system_id, component_id)
        self.signing = signing
        self.sent = 0
        self.received = 0
        self.dropped = {"bad_data": 0, "oversize": 0, "throttled": 0, "too_many": 0}
        """Frames or datagrams dropped by the link, by reason (signing: ``signing.dropped``)."""

    def encode(self, msg: Any) -> bytes:
        """The MAVLink 2 frame of ``msg`` (or a ``Payload``), next sequence number, signed."""
        signing = self.signing
        if signing is not None and signing.keys.key is not None:
            return signing.encode(self.codec, msg)
        return encode_frame(self.codec, msg)

    def send(self, msg: Any) -> None:
        """Encode and send ``msg`` to every peer of the link."""
        self.send_bytes(self.encode(msg))

    def send_bytes(self, frame: bytes) -> None:
        """Send an already encoded frame to every peer."""
        raise NotImplementedError

    def send_to(self, msg: Any, address: Address | None) -> None:
        """Send to one peer (UDP) or the peer (TCP)."""
        self.send(msg)

    @property
    def connected(self) -> bool:
        """True when the link has somewhere to send to."""
        raise NotImplementedError


class BatchedLink(Link):
    """A link whose frames sent within one event-loop callback leave together after it.

    :meth:`send_bytes` queues; the batch is handed to :meth:`send_batch` once, in a
    ``loop.call_soon`` after the current callback (as PX4 fills a network buffer per loop),
    so a control step never waits for the transport.  :meth:`flush` sends the batch now;
    a frame that would take the batch past :attr:`max_batch_bytes` sends it first.
    """

    #: Bytes a batch may hold before it is sent early (no limit unless a subclass sets one).
    max_batch_bytes: int = sys.maxsize

    def __init__(self, name: str, system_id: int, component_id: int,
                 signing: LinkSigning | None = None) -> None:
        super().__init__(name, system_id, component_id, signing)
        self._pending: list[bytes] = []
        self._pending_bytes = 0
        self._flush_handle: asyncio.Handle | None = None

    def send_bytes(self, frame: bytes) -> None:
        """Queue one or several frames; they leave with the others of this callback."""
        if self._pending_bytes + len(frame) > self.max_batch_bytes:
            self.flush()
        self._pending.append(frame)
        self._pending_bytes += len(frame)
        if self._flush_handle is None:
            self._flush_handle = asyncio.get_running_loop().call_soon(self.flush)

    def flush(self) -> None:
        """Send the queued frames now."""
        if self._flush_handle is not None:
            self._flush_handle.cancel()
            self._flush_handle = None
        pending = self._pending
        if not pending:
            return
        self._pending = []
        self._pending_bytes = 0
        self.send_batch(pending)

    def send_batch(self, frames: list[bytes]) -> None:
        """Send the frames queued during one callback (in order)."""
        raise NotImplementedError


class StreamLink(Link):
    """A link over a byte stream to one peer (TCP, the shared-memory rings): frame dispatch.

    Subclasses set ``_parser`` (a :class:`~mavlink_dialect.fastcodec.StreamParser`),
    ``_on_message``, ``peer``, ``_transport`` (None once closed) and ``_closed`` (a future
    done when the connection has ended).
    """

    _parser: Any
    _on_message: MessageHandler
    peer: Address | None
    _transport: Any
    _closed: asyncio.Future[None]

    def abort(self) -> None:
        """Drop the connection now, discarding what is unsent."""
        if self._transport is not None:
            self._transport.abort()

    def close(self) -> None:
        """Close after what is buffered (a ring's content stays readable for the peer)."""
        if self._transport is not None:
            self._transport.close()

    async def wait_closed(self) -> None:
        """Wait until the connection has ended."""
        await asyncio.shield(self._closed)

    def dispatch(self, data: bytes) -> None:
        """Parse and dispatch every complete frame of ``data`` (signing checked)."""
        signing = self.signing
        for msg in self._parser.parse(data):
            if msg.get_type() == "BAD_DATA":
                self.dropped["bad_data"] += 1
                continue
            if signing is not None and signing.check(msg) == DROP:
                continue
            self.received += 1
            try:
                self._on_message(msg, self, self.peer)
            except Exception:  # a bad handler must not drop the connection
                log.exception("handler failed on %s from %s", msg.get_type(), self.peer)
            if self._transport is None:
                return


class TcpLink(StreamLink, asyncio.Protocol):
    """MAVLink over one TCP connection (client or accepted server side).

    An asyncio protocol: ``on_open(link)`` is called when connected, each decoded message
    is handed to ``on_message(msg, link, peer)`` as the bytes arrive, and
    ``on_close(link)`` is called once when the connection ends.
    Create it with ``loop.create_connection`` / ``loop.create_server``.
    """

    def __init__(
        self, name: str, system_id: int, component_id: int, on_message: MessageHandler,
        on_close: Callable[[TcpLink], None] | None = None,
        on_open: Callable[[TcpLink], None] | None = None,
        signing: LinkSigning | None = None, reply_spin_s: float = SPIN_S,
    ) -> None:
        super().__init__(name, system_id, component_id, signing)
        self._on_message = on_message
        self._on_close = on_close
        self._on_open = on_open
        self._parser = fastcodec.StreamParser(make_codec(system_id, component_id))
        self._loop = asyncio.get_running_loop()
        self._transport: asyncio.Transport | None = None
        self._closed = self._loop.create_future()
        self.peer: Address | None = None
        self._reply_spin_s = reply_spin_s
        self.spin: ReplySpin | None = None
        """The spin for the answer to a write (None: off, or a blocking socket)."""

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        """Keep the transport and the peer's address."""
        self._transport = transport  # type: ignore[assignment]
        peer = transport.get_extra_info("peername")
        self.peer = (peer[0], peer[1]) if peer else None
        sock = transport.get_extra_info("socket")
        fd = sock.fileno() if sock is not None else -1
        if self._reply_spin_s > 0.0 and ReplySpin.usable(fd):
            self.spin = ReplySpin(self._loop, fd, self.data_received, lambda: self.connected,
                                  self._reply_spin_s)
        if self._on_open is not None:
            self._on_open(self)

    def data_received(self, data: bytes) -> None:
        """Parse and dispatch every complete frame."""
        self.dispatch(data)

    def connection_lost(self, exc: Exception | None) -> None:
        """Note the end of the connection and tell the owner."""
        self._transport = None
        if self.spin is not None:
            self.spin.close()
        if not self._closed.done():
            self._closed.set_result(None)
        if self._on_close is not None:
            self._on_close(self)

    def send_bytes(self, frame: bytes) -> None:
        """Write a frame; dropped silently once the connection is closed."""
        transport = self._transport
        if transport is None or transport.is_closing():
            return
        transport.write(frame)
        self.sent += 1
        if self.spin is not None:
            self.spin.arm()

    @property
    def connected(self) -> bool:
        """True until the connection closes."""
        return self._transport is not None and not self._transport.is_closing()

    @property
    def write_buffer_size(self) -> int:
        """Bytes written but not yet taken by the kernel."""
        return self._transport.get_write_buffer_size() if self._transport is not None else 0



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
    per peer (a :class:`BatchedLink`), up to :data:`DATAGRAM_MAX_BYTES`.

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
