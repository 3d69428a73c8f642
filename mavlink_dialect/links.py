"""MAVLink 2 over asyncio: the common link, the batched link and the TCP stream link.

Frames are parsed by :class:`~mavlink_dialect.fastcodec.StreamParser` (pymavlink's parser
of our dialect, the hot messages by the fast codec), never by polling: the sockets are
asyncio transports and every decoded message is handed to the caller as it arrives.  Each
link owns one ``MAVLink`` object for its sequence numbers and one parser per peer stream.
The UDP link, a :class:`BatchedLink` with a set of peers, is :mod:`mavlink_dialect.udp_link`.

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
import logging
import sys
from collections.abc import Callable, Iterable
from typing import Any

from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.endpoints import parse_endpoint as parse_endpoint  # re-exported
from mavlink_dialect.reply_spin import SPIN_S, ReplySpin
from mavlink_dialect.signing import DROP, LinkSigning

log = logging.getLogger("mavlink_dialect.links")

Address = tuple[str, int]
MessageHandler = Callable[[Any, "Link", Address | None], None]


def encode_frame(codec: Any, msg: Any) -> bytes:
    """Pack ``msg`` with ``codec``, sequence number advanced (:func:`fastcodec.encode`)."""
    return fastcodec.encode(codec, msg)


def make_codec(system_id: int, component_id: int) -> Any:
    """A pymavlink ``MAVLink`` object of our dialect, MAVLink 2, robust parsing on."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


class Link:
    """Common part of the links: encoding with our system and component id, delivery."""

    name: str
    _on_message: MessageHandler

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

    def encode_all(self, msgs: Iterable[Any]) -> bytes:
        """The frames :meth:`encode` gives for ``msgs``, in order, joined (one write)."""
        signing = self.signing
        if signing is not None and signing.keys.key is not None:
            codec = self.codec
            return b"".join([signing.encode(codec, m) for m in msgs])
        return fastcodec.frame_all(self.codec, msgs)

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

    def deliver(self, msgs: Iterable[Any], peer: Address | None) -> None:
        """Hand each frame of ``msgs`` that parsed and passes the signing check on.

        Each goes to ``_on_message`` (counted in ``received``; the others in
        ``dropped["bad_data"]`` and ``signing.dropped``), until the link stops receiving
        (:attr:`receiving`).  A handler's exception is logged, never raised: a bad handler
        must not stop the link.
        """
        signing = self.signing
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.dropped["bad_data"] += 1
                continue
            if signing is not None and signing.check(msg) == DROP:
                continue
            self.received += 1
            try:
                self._on_message(msg, self, peer)
            except Exception:
                log.exception("%s: handler failed on %s from %s", self.name, msg.get_type(),
                              peer)
            if not self.receiving:
                return

    @property
    def receiving(self) -> bool:
        """False once the link has closed: the frames after it are not delivered."""
        return True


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
        """Parse and deliver every complete frame of ``data`` (:meth:`Link.deliver`)."""
        self.deliver(self._parser.parse(data), self.peer)

    @property
    def receiving(self) -> bool:
        """False once the connection is closed (a handler may close it)."""
        return self._transport is not None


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
