"""The ground-station links of the autopilot, their stream tables, and sending to them.

Every link (UDP as PX4: GCS and offboard API; any extra transport such as Zenoh) has its
own :class:`~autopilot.streams.StreamTable` and its own sequence numbers.  A message sent
on several links is built and packed once (the payload), framed per link, and logged once
(the first frame).

A link fails alone: an exception of its transport (an OSError of a socket, a Zenoh session
that died), whether it comes while a frame is queued or when the batch leaves after the
control step, never reaches the caller (the control step); the first one of each link is
said once (the process log and a STATUSTEXT, which the other links carry), and the link is
still tried (a transport that recovers carries the messages again).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from autopilot.flight_log import FlightLog
from autopilot.streams import DISABLED, StreamTable
from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.fastcodec import Payload
from mavlink_dialect.links import Address, BatchedLink, Link
from mavlink_dialect.statustext import statustext_messages
from mavlink_dialect.udp_link import UdpLink

log = logging.getLogger("autopilot")
_M = mavlink
_UNBUILT = object()


def _packed(msg: Any) -> Any:
    """``msg`` (or each message of a list) as a payload packed once, where it is hot."""
    if msg is None or type(msg) is Payload:
        return msg
    if type(msg) is list:
        return [_packed(m) for m in msg]
    try:
        return fastcodec.payload_of(msg) or msg
    except Exception:  # fields it cannot pack: each link's encode says so, as before
        return msg


def _frames_itself(link: Any) -> bool:
    """True when ``link`` frames as :func:`fastcodec.frame_payload` does (it does not sign)."""
    if type(link).encode is not Link.encode:  # a transport with its own encoding
        return False
    signing = link.signing
    return (signing is None or signing.keys.key is None) and not link.codec.signing.sign_outgoing


@dataclass(slots=True)
class GroundLink:
    """A ground-station link (UDP, or another transport) and its stream table."""

    link: Any
    streams: StreamTable
    failure: str | None = None
    """The first send failure of the link (said once), None while it never failed."""


class GroundStations:
    """Every ground-station link of one vehicle, writing what it sends to the flight log."""

    def __init__(self, flight_log: FlightLog, now_us: Callable[[], int]) -> None:
        self.links: list[GroundLink] = []
        self.flight_log = flight_log
        self._now_us = now_us
        self._statustext_id = 0

    def add(self, link: Any, streams: StreamTable) -> None:
        """Serve one more link (a failure of its batches, sent later, is caught too)."""
        g = GroundLink(link, streams)
        self.links.append(g)
        if isinstance(link, BatchedLink):
            send_batch = link.send_batch

            def guarded(frames: list[bytes]) -> None:
                try:
                    send_batch(frames)
                except Exception as exc:  # the transport's failure, said once
                    self.link_failed(g, exc)

            link.send_batch = guarded  # type: ignore[method-assign]

    def link_failed(self, g: GroundLink, exc: BaseException) -> None:
        """Note a send failure of one link; the first one is said once, after this callback."""
        if g.failure is not None:
            return
        name = getattr(g.link, "name", "?")
        g.failure = f"link {name}: send failed ({type(exc).__name__}: {exc})"
        text = g.failure + "; the other links go on"
        try:
            asyncio.get_running_loop().call_soon(self.statustext, _M.MAV_SEVERITY_ERROR, text)
        except RuntimeError:  # no event loop (a test): say it now
            self.statustext(_M.MAV_SEVERITY_ERROR, text)

    def _send(self, g: GroundLink, msg: Any) -> bytes | None:
        """Encode and send ``msg`` on one link (its own sequence numbers); None if it failed."""
        try:
            frame: bytes = g.link.encode(msg)
            g.link.send_bytes(frame)
        except Exception as exc:  # this link fails alone
            self.link_failed(g, exc)
            return None
        return frame

    def table(self, link: Any) -> StreamTable | None:
        """The stream table of ``link`` (None for a link that is not ours)."""
        for g in self.links:
            if g.link is link:
                return g.streams
        return None

    def broadcast(self, msg: Any, stream: int | None = None) -> None:
        """Send ``msg`` on every link and log it.

        With ``stream``, only on the links where that stream is enabled (STATUSTEXT: the
        texts go out as they occur; SET_MESSAGE_INTERVAL -1 stops them on a link).
        """
        logged = False
        try:
            packed = fastcodec.text_payload_of(msg)  # NAMED_VALUE_FLOAT ...: packed once
        except Exception:  # noqa: BLE001 - left to each link's own encode, which fails alone
            packed = None
        if packed is not None:
            msg = packed
        for g in self.links:
            if stream is not None and g.streams.interval_us(stream) == DISABLED:
                continue
            frame = self._send(g, msg)
            if frame is not None and not logged:
                self.flight_log.write(self._now_us(), frame)
                logged = True

    def reply(self, msg: Any, link: Link, address: Address | None) -> None:
        """Send ``msg`` to one peer of one link, and log it."""
        try:
            frame = link.encode(msg)
            if isinstance(link, UdpLink) and address is not None:
                link.send_frame_to(frame, address)
            else:
                link.send_bytes(frame)
        except Exception as exc:  # this link fails alone
            for g in self.links:
                if g.link is link:
                    self.link_failed(g, exc)
            return
        self.flight_log.write(self._now_us(), frame)

    def statustext(self, severity: int, text: str, link: Link | None = None,
                   address: Address | None = None) -> None:
        """A STATUSTEXT to every ground station (or to one), also written to the log."""
        log.log(logging.WARNING if severity <= _M.MAV_SEVERITY_WARNING else logging.INFO,
                "%s", text)
        self._statustext_id = self._statustext_id % 65535 + 1
        for msg in statustext_messages(severity, text, self._statustext_id):
            if link is not None:
                self.reply(msg, link, address)
            else:
                self.broadcast(msg, _M.MAVLINK_MSG_ID_STATUSTEXT)

    def send_streams(self, now_us: int, build: Callable[[int], Any],
                     step: dict[int, Any] | None = None) -> None:
        """Send every message that is due on each link (each built and packed once).

        ``step``: messages of this step already built and logged (by id).  A message of a
        hot type (:data:`mavlink_dialect.fastcodec.CODECS`) is packed once for all the
        links (a :class:`~mavlink_dialect.fastcodec.Payload`); each link that does not sign
        frames it with its own sequence number, the others encode it as before.  The first
        frame of each message (each of a list's) is logged.
        """
        built: dict[int, Any] = {} if step is None else dict(step)
        logged = set(built)
        write = self.flight_log.write if self.flight_log.active else None
        frame_payload = fastcodec.frame_payload
        for g in self.links:
            due = g.streams.due_all(now_us)
            if not due:
                continue
            link = g.link
            plain = _frames_itself(link)
            codec = link.codec if plain else None
            send = link.send_bytes
            for msg_id in due:
                msg = built.get(msg_id, _UNBUILT)
                if msg is _UNBUILT:
                    msg = built[msg_id] = _packed(build(msg_id))
                if msg is None:
                    continue
                written = False
                for one in msg if type(msg) is list else (msg,):  # a list: one per name
                    try:
                        frame = frame_payload(codec, one) if plain and type(one) is Payload \
                            else link.encode(one)
                        send(frame)
                    except Exception as exc:  # this link fails alone
                        self.link_failed(g, exc)
                        continue
                    if write is not None and msg_id not in logged:
                        write(now_us, frame)
                        written = True
                if written:
                    logged.add(msg_id)

    def restart_streams(self) -> None:
        """Start every stream's schedule again (a new simulator restarted the time)."""
        for g in self.links:
            g.streams.restart()
