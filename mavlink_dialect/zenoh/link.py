"""A MAVLink link over Zenoh: :class:`ZenohLink`, on a session node.

Publishing happens on the loop thread after the callback that queued it (a
:class:`~mavlink_dialect.links.BatchedLink`, as :class:`~mavlink_dialect.udp_link.UdpLink`
gathers its datagrams), so a control step never waits for Zenoh.  Signing as on every link
(:mod:`mavlink_dialect.links`): with a :class:`~mavlink_dialect.signing.LinkSigning`, every
frame published is signed (13 more bytes, which :func:`frame_length` counts: still one frame
per telemetry key) and every frame received is checked, the unsigned, badly signed and
replayed ones dropped and counted in ``signing.dropped``.
"""

from __future__ import annotations

from typing import Any

from mavlink_dialect.frames import frame_header, frame_length, split_frames
from mavlink_dialect.links import Address, BatchedLink, MessageHandler, make_codec
from mavlink_dialect.signing import LinkSigning
from mavlink_dialect.zenoh.keys import DEFAULT_PREFIX, command_key, message_name, telemetry_key
from mavlink_dialect.zenoh.node import ZenohNode


class ZenohLink(BatchedLink):
    """A MAVLink link over Zenoh (the autopilot's Zenoh ground-station link).

    Sends: every frame is published on ``<prefix>/<sysid>/<compid>/<MESSAGE_NAME>`` from
    its own header (so a frame forwarded from another component keeps its key), after the
    current event-loop callback.  Receives: the frames published on
    ``<prefix>/<system_id>/in``, decoded and handed to ``on_message(msg, link, None)`` on
    the event loop.  There is one "peer", the Zenoh network: a reply is published as
    everything else (its key names its sender, its fields its target).  With ``signing``
    (the vehicle's key) frames are signed and checked as on the UDP and TCP links.
    """

    def __init__(self, name: str, system_id: int, component_id: int,
                 on_message: MessageHandler, *, node: ZenohNode,
                 prefix: str = DEFAULT_PREFIX, signing: LinkSigning | None = None) -> None:
        super().__init__(name, system_id, component_id, signing)
        self.node = node
        self.prefix = prefix
        self.system_id = system_id
        self._on_message = on_message
        self._parser = make_codec(system_id, component_id)
        self._keys: dict[tuple[int, int, int], str] = {}

    @property
    def command_key(self) -> str:
        """The key this link takes frames from."""
        return command_key(self.prefix, self.system_id)

    async def open(self, *, wait_s: float = 0.0) -> ZenohLink:
        """Subscribe to the command key and start the session."""
        self.node.subscribe(self.command_key, self._on_sample)
        await self.node.start(wait_s=wait_s)
        return self

    def _on_sample(self, key: str, payload: bytes) -> None:
        self.deliver(self._parser.parse_buffer(payload) or (), None)

    def key_of(self, frame: bytes) -> str | None:
        """The telemetry key of a frame (None if it is not one)."""
        header = frame_header(frame)
        if header is None:
            return None
        key = self._keys.get(header)
        if key is None:
            key = self._keys[header] = telemetry_key(self.prefix, header[0], header[1],
                                                     message_name(header[2]))
        return key

    def send_batch(self, frames: list[bytes]) -> None:
        """Publish the queued frames, each on its key (a buffer of several is split)."""
        for data in frames:
            for frame in (data,) if frame_length(data) == len(data) else split_frames(data):
                key = self.key_of(frame)
                if key is not None:
                    self.node.put(key, frame)
                    self.sent += 1

    def send_frame_to(self, frame: bytes, address: Address | None) -> None:
        """A reply: published as everything else (after what is queued)."""
        self.send_bytes(frame)

    def send_to(self, msg: Any, address: Address | None) -> None:
        """Encode and publish (there is one peer, the Zenoh network)."""
        self.send(msg)

    @property
    def connected(self) -> bool:
        """True when the session has a router or peer."""
        return self.node.connected

    async def close(self) -> None:
        """Publish what is queued, then close the session."""
        self.flush()
        await self.node.close()
