"""A fast MAVLink 2 codec for the messages of every control step, byte-identical to pymavlink.

pymavlink builds a header object, strips trailing zeros byte by byte and decodes through a
generic loop; per control step that is tens of microseconds.  Here each hot message type
gets a packer and an unpacker compiled once (Python source generated from the dialect's
generated class: its field order, types, array lengths and CRC_EXTRA, which come from the
XML), so one frame costs a ``struct`` call, ``bytes.rstrip`` and one CRC call:

- :func:`encode` gives exactly the frame ``msg.pack(codec)`` gives (MAVLink 2 header, the
  codec's sequence number, system and component ids, trailing zeros truncated, the CRC
  with CRC_EXTRA) and advances the sequence number, as :func:`mavlink_dialect.links.encode_frame`.
  Signing (``codec.signing.sign_outgoing``), MAVLink 1 and the other message types go to
  pymavlink.
- :func:`decode` turns a whole unsigned frame of a hot type into the same message object
  pymavlink's ``MAVLink.decode`` builds (fields, header, CRC, buffer); anything else
  (signed, another type, a bad CRC or length) returns None, for pymavlink to handle.
- :class:`Payload` (from :func:`payload_packer`) is one message packed once, without the
  pymavlink object: its payload bytes, framed per link by :func:`encode` (header, the
  link's sequence number, CRC) in the bytes ``msg.pack(codec)`` gives for the message built
  from the same fields.  A message sent on several links and logged is packed once:
  :func:`payload_of` packs a pymavlink message of a hot type, :func:`frame_payload` frames
  a payload for a link that does not sign, :func:`text_payload_packer` packs the types
  with text names (NAMED_VALUE_FLOAT, DEBUG_VECT) in the same way.
- :class:`FrameSplitter` cuts a byte stream into whole frames and the bytes between them,
  so a link decodes hot frames here and hands everything else, in order, to pymavlink's
  parser (whose counts of bad data then stay what they were).

:data:`HOT` lists the types: the samples and commands of the HIL link, the law's status
and the telemetry streamed every loop.  Equality with pymavlink is property-tested on
random field values (``tests/unit/test_fastcodec.py``).
"""

from __future__ import annotations

import inspect
import os
import struct
from collections.abc import Callable, Iterable
from typing import Any

from mavlink_dialect import mavlink

MAGIC_V1, MAGIC_V2 = 0xFE, 0xFD
HEADER_LEN = 10
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13
HOT: tuple[str, ...] = (
    "HEARTBEAT", "ATTITUDE_QUATERNION", "ATTITUDE", "ATTITUDE_TARGET", "HIL_STATE_QUATERNION",
    "HIL_ACTUATOR_CONTROLS", "HIL_SENSOR", "BA_CONTROLLER_STATUS", "SET_ATTITUDE_TARGET",
    "ACTUATOR_OUTPUT_STATUS", "NAMED_VALUE_FLOAT", "DEBUG_VECT", "SYS_STATUS", "ALTITUDE",
    "VFR_HUD", "EXTENDED_SYS_STATE", "MANUAL_CONTROL", "RC_CHANNELS", "TIMESYNC",
    "SYSTEM_TIME",
)
"""The message types of the fast path (those of them the dialect has and that carry no
text: char fields go to pymavlink)."""

_HEADER = struct.Struct("<BBBBBBBHB")
_Header = mavlink.MAVLink_header
_HeaderNew = _Header.__new__
_CRC = struct.Struct("<H")
_crc16: Callable[[bytes, int], int] | None
try:
    import fastcrc

    _crc16 = fastcrc.crc16.mcrf4xx
except ImportError:  # pragma: no cover - fastcrc ships with pymavlink's extras
    _crc16 = None


def crc16(data: bytes) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25 CRC) of ``data``."""
    if _crc16 is not None:
        return _crc16(data, 0xFFFF)
    return mavlink.x25crc(data).crc


class Codec:
    """The compiled packer and unpacker of one message type."""

    __slots__ = ("cls", "msg_id", "crc_extra", "struct", "size", "values", "fill",
                 "frame", "payload", "state", "id_low", "id_high")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msg_id = cls.id
        self.crc_extra = bytes((cls.crc_extra,))
        self.struct = cls.unpacker
        self.size = cls.unpacker.size
        self.id_low, self.id_high = cls.id & 0xFFFF, cls.id >> 16
        self.values, self.fill, self.frame, self.payload, self.state = _compile(self)

    def message(self, t: tuple[Any, ...]) -> Any:
        """The pymavlink message of the unpacked wire values ``t`` (no header)."""
        cls = self.cls
        m = cls.__new__(cls)
        mavlink.MAVLink_message.__init__(m, cls.id, cls.msgname)  # as the class's __init__
        m._fieldnames = cls.fieldnames
        m._instance_field, m._instance_offset = cls.instance_field, cls.instance_offset
        self.fill(m, t)
        return m


class Payload:
    """One message packed once: its type's :class:`Codec` and its payload (zeros cut).

    :func:`encode` frames it for a link; :meth:`message` gives the pymavlink message of the
    same fields (for signing, and for code that reads fields).
    """

    __slots__ = ("codec", "data", "fields")

    def __init__(self, codec: Codec | TextCodec, data: bytes,
                 fields: tuple[Any, ...] | None = None) -> None:
        self.codec = codec
        self.data = data
        self.fields = fields
        """The class's arguments, kept for the types with text (:class:`TextCodec`)."""

    @property
    def id(self) -> int:
        """The message id (as a pymavlink message class's ``id``)."""
        return self.codec.msg_id

    def get_type(self) -> str:
        """The message name, as pymavlink's ``get_type``."""
        return str(self.codec.cls.msgname)

    def pack(self, mav: Any) -> bytes:
        """Pymavlink's frame of :meth:`message` (signed when ``mav`` signs), as ``msg.pack``."""
        return bytes(self.message().pack(mav))

    def message(self) -> Any:
        """The pymavlink message of these fields (its frame is this payload's)."""
        c = self.codec
        if self.fields is not None:
            return c.cls(*self.fields)
        assert isinstance(c, Codec)
        data = self.data
        if len(data) < c.size:
            data = data + bytes(c.size - len(data))
        return c.message(c.struct.unpack(data))


class TextCodec:
    """The packer of a type with text fields and no other array (NAMED_VALUE_FLOAT ...).

    Text (``char[N]``) is given as bytes, as the message classes take it.  Packing only:
    pymavlink decodes these types.
    """

    __slots__ = ("cls", "msg_id", "crc_extra", "id_low", "id_high", "payload")

    def __init__(self, cls: Any) -> None:
        arrays = [n for n, k in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True)
                  if k and cls.fieldtypes[cls.fieldnames.index(n)] != "char"]
        if arrays:
            raise ValueError(f"{cls.msgname}: arrays other than text: {arrays}")
        self.cls = cls
        self.msg_id = cls.id
        self.crc_extra = bytes((cls.crc_extra,))
        self.id_low, self.id_high = cls.id & 0xFFFF, cls.id >> 16
        order = ", ".join(f"f[{cls.fieldnames.index(n)}]" for n in cls.ordered_fieldnames)
        source = (f"def payload(*f):\n"
                  f"    return Payload(CODEC, pack({order}).rstrip(ZERO) or ZERO, f)\n")
        scope: dict[str, Any] = {"pack": cls.unpacker.pack, "ZERO": b"\0",
                                 "Payload": Payload, "CODEC": self}
        exec(compile(source, f"<fastcodec {cls.msgname}>", "exec"), scope)  # noqa: S102
        self.payload: Callable[..., Payload] = scope["payload"]


def text_payload_packer(name: str) -> Callable[..., Any]:
    """``payload(*fields)`` of a type with text fields (:class:`TextCodec`).

    A :class:`Payload` whose frame is ``msg.pack``'s for ``cls(*fields)`` (text as bytes);
    with ``BA_FASTCODEC=0`` the message class itself (as :func:`payload_packer`).
    """
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    return TextCodec(cls).payload if ENABLED else cls


def _compile(c: Codec) -> tuple[Any, Any, Any, Any, Any]:
    """The generated functions of one message type.

    ``values(msg)`` (wire order, arrays expanded), ``fill(msg, t)``,
    ``frame(codec, *fields)``, ``payload(*fields)`` (the fields as the message class
    takes them; ``payload`` gives a :class:`Payload`) and ``state(t, header, buf, crc)``
    (the ``__dict__`` pymavlink's decode gives a message of the unpacked values ``t``).
    """
    cls = c.cls
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # wire order
    wire: list[str] = []
    position: dict[str, tuple[int, int]] = {}
    for name in cls.ordered_fieldnames:
        n = lengths[name]
        position[name] = (len(wire), n)
        wire.extend([name] if n == 0 else [f"{name}[{i}]" for i in range(n)])
    fills, items = [], []
    for name in cls.fieldnames:
        start, n = position[name]
        value = f"t[{start}]" if n == 0 else f"list(t[{start}:{start + n}])"
        fills.append(f"m.{name} = {value}")
        items.append(f"{name!r}: {value}")
    defaults = {name: p.default for name, p in inspect.signature(cls.__init__).parameters.items()
                if p.default is not inspect.Parameter.empty}  # the extension fields
    args = ", ".join(f"f_{name}" + (f"=DEFAULT_{name}" if name in defaults else "")
                     for name in cls.fieldnames)
    source = (
        f"def values(m):\n    return ({', '.join('m.' + w for w in wire)},)\n"
        f"def fill(m, t):\n    " + "\n    ".join(fills) + "\n"
        f"def frame(codec, {args}):\n"
        f"    payload = pack({', '.join('f_' + w for w in wire)}).rstrip(ZERO) or ZERO\n"
        f"    seq = codec.seq\n"
        f"    body = header(MAGIC, len(payload), 0, 0, seq, codec.srcSystem, "
        f"codec.srcComponent, {c.id_low}, {c.id_high}) + payload\n"
        f"    codec.seq = (seq + 1) % 256\n"
        f"    return body + crc_pack(crc16(body[1:] + EXTRA))\n"
        f"def payload({args}):\n"
        f"    return Payload(CODEC, pack({', '.join('f_' + w for w in wire)}).rstrip(ZERO)"
        f" or ZERO)\n"
        f"def state(t, header, buf, crc):\n"
        f"    return {{'_header': header, '_msgbuf': buf, '_payload': buf[6:-2], '_crc': crc, "
        f"'_fieldnames': FIELDNAMES, '_type': TYPE, '_signed': False, '_link_id': None, "
        f"'_instances': None, '_instance_field': INSTANCE_FIELD, "
        f"'_instance_offset': INSTANCE_OFFSET, {', '.join(items)}}}\n")
    scope: dict[str, Any] = {"pack": c.struct.pack, "ZERO": b"\0", "header": _HEADER.pack,
                             "MAGIC": MAGIC_V2, "crc_pack": _CRC.pack, "crc16": crc16,
                             "EXTRA": c.crc_extra, "Payload": Payload, "CODEC": c,
                             "FIELDNAMES": cls.fieldnames, "TYPE": cls.msgname,
                             "INSTANCE_FIELD": cls.instance_field,
                             "INSTANCE_OFFSET": cls.instance_offset,
                             **{f"DEFAULT_{name}": d for name, d in defaults.items()}}
    exec(compile(source, f"<fastcodec {cls.msgname}>", "exec"), scope)  # noqa: S102
    return scope["values"], scope["fill"], scope["frame"], scope["payload"], scope["state"]


def packer(name: str) -> Callable[..., bytes]:
    """``frame(codec, *fields)`` of message type ``name``, without building the message.

    The bytes :func:`encode` gives for the message built from the same fields (unsigned
    codecs only); KeyError for a type that is not hot.
    """
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    return CODECS[cls.id].frame


def payload_packer(name: str) -> Callable[..., Any]:
    """``payload(*fields)`` of message type ``name``: a :class:`Payload`, packed once.

    Without the fast codec (``BA_FASTCODEC=0``, or a type that is not hot) the pymavlink
    message class itself, so that callers get something :func:`encode` frames either way.
    """
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    c = CODECS.get(cls.id)
    return cls if c is None else c.payload


def _codecs(names: Iterable[str]) -> dict[int, Codec]:
    out: dict[int, Codec] = {}
    for name in names:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message", None)
        if cls is None or "char" in cls.fieldtypes:
            continue
        out[cls.id] = Codec(cls)
    return out


ENABLED = os.environ.get("BA_FASTCODEC", "1") != "0"
"""``BA_FASTCODEC=0`` in the environment leaves every frame to pymavlink (to measure the
two paths side by side: ``bench/bench_loop.py --compare-codec``)."""
CODECS: dict[int, Codec] = _codecs(HOT) if ENABLED else {}
"""Message id -> its compiled codec."""


def encode(codec: Any, msg: Any) -> bytes:
    """The frame ``msg.pack(codec)`` gives, with ``codec``'s sequence number then advanced.

    ``msg`` a pymavlink message or a :class:`Payload` (the frame of its message).
    """
    if type(msg) is Payload:
        c = msg.codec
        payload = msg.data
    else:
        c = CODECS.get(type(msg).id)  # not msg.id: HIL_SENSOR has a field "id"
        payload = None
    if c is None or codec.signing.sign_outgoing:
        frame = msg.pack(codec)
        codec.seq = (codec.seq + 1) % 256
        return frame
    if payload is None:
        payload = c.struct.pack(*c.values(msg)).rstrip(b"\0") or b"\0"
    header = _HEADER.pack(MAGIC_V2, len(payload), 0, 0, codec.seq, codec.srcSystem,
                          codec.srcComponent, c.id_low, c.id_high)
    body = header + payload
    frame = body + _CRC.pack(crc16(body[1:] + c.crc_extra))
    codec.seq = (codec.seq + 1) % 256
    return frame


def payload_of(msg: Any) -> Payload | None:
    """``msg`` (a pymavlink message) packed once as a :class:`Payload`; None if not hot."""
    c = CODECS.get(type(msg).id)
    if c is None:
        return None
    return Payload(c, c.struct.pack(*c.values(msg)).rstrip(b"\0") or b"\0")


def frame_payload(codec: Any, p: Payload) -> bytes:
    """:func:`encode` of a :class:`Payload` for a codec that does not sign (no check)."""
    c = p.codec
    data = p.data
    seq = codec.seq
    body = _header_pack(MAGIC_V2, len(data), 0, 0, seq, codec.srcSystem, codec.srcComponent,
                        c.id_low, c.id_high) + data
    codec.seq = (seq + 1) & 0xFF
    if _crc16 is not None:
        return body + _crc_pack(_crc16(body[1:] + c.crc_extra, 0xFFFF))
    return body + _crc_pack(crc16(body[1:] + c.crc_extra))  # pragma: no cover


_header_pack = _HEADER.pack
_crc_pack = _CRC.pack


def decode(frame: bytes | bytearray) -> Any | None:
    """The message of one whole unsigned MAVLink 2 frame of a hot type; None otherwise.

    None also for a frame whose length or CRC does not check: pymavlink's parser then
    reports it as it always has.
    """
    if len(frame) < HEADER_LEN + 2 or frame[0] != MAGIC_V2 or frame[2] != 0:
        return None
    c = CODECS.get(frame[7] | frame[8] << 8 | frame[9] << 16)
    mlen = frame[1]
    if c is None or len(frame) != HEADER_LEN + mlen + 2:
        return None
    crc = frame[-2] | frame[-1] << 8
    view = memoryview(frame)
    if _crc16 is not None:
        ok = _crc16(c.crc_extra, _crc16(view[1:-2], 0xFFFF)) == crc
    else:  # pragma: no cover
        ok = crc16(bytes(view[1:-2]) + c.crc_extra) == crc
    if not ok:
        return None
    size = c.size
    if mlen >= size:
        t = c.struct.unpack_from(frame, HEADER_LEN)
    else:
        t = c.struct.unpack(bytes(view[HEADER_LEN:HEADER_LEN + mlen]) + bytes(size - mlen))
    cls = c.cls
    m = cls.__new__(cls)
    header = _HeaderNew(_Header)
    header.__dict__ = {"mlen": mlen, "seq": frame[4], "srcSystem": frame[5],
                       "srcComponent": frame[6], "msgId": c.msg_id, "incompat_flags": 0,
                       "compat_flags": frame[3]}
    m.__dict__ = c.state(t, header, bytearray(frame), crc)  # as pymavlink's decode sets it
    return m


class FrameSplitter:
    """Cut a byte stream (TCP) into whole MAVLink frames and the bytes between them.

    :meth:`feed` returns the pieces in order: ``(True, frame)`` for a whole frame (by its
    header's length and signature flag, unchecked) and ``(False, other)`` for bytes that
    start no frame; a frame cut by the end of the data waits for the next feed.
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[tuple[bool, bytes]]:
        """The pieces the stream holds now."""
        buf = self._buf
        buf += data
        out: list[tuple[bool, bytes]] = []
        pos, end = 0, len(buf)
        while pos < end:
            magic = buf[pos]
            if magic not in (MAGIC_V1, MAGIC_V2):
                nxt = _next_magic(buf, pos + 1)
                out.append((False, bytes(buf[pos:nxt])))
                pos = nxt
                continue
            if end - pos < 3:
                break
            if magic == MAGIC_V2:
                n = HEADER_LEN + buf[pos + 1] + 2
                if buf[pos + 2] & IFLAG_SIGNED:
                    n += SIGNATURE_LEN
            else:
                n = 6 + buf[pos + 1] + 2
            if end - pos < n:
                break
            out.append((True, bytes(buf[pos:pos + n])))
            pos += n
        del buf[:pos]
        return out


def _next_magic(buf: bytearray, start: int) -> int:
    """Index of the next frame magic at or after ``start`` (the end if none)."""
    hits = [i for i in (buf.find(MAGIC_V2, start), buf.find(MAGIC_V1, start)) if i >= 0]
    return min(hits) if hits else len(buf)


class StreamParser:
    """A byte stream's messages: hot frames decoded here, everything else by pymavlink.

    ``parser`` is a pymavlink ``MAVLink`` object (robust parsing on); the bytes it is
    given are the stream's own, in order, less the hot frames decoded here, so its state
    and its BAD_DATA reports are those it would have had alone.
    """

    def __init__(self, parser: Any) -> None:
        self.parser = parser
        self.splitter = FrameSplitter()

    def parse(self, data: bytes) -> list[Any]:
        """The messages completed by ``data``, in stream order."""
        out: list[Any] = []
        for is_frame, piece in self.splitter.feed(data):
            msg = decode(piece) if is_frame else None
            if msg is not None:
                out.append(msg)
            else:
                out.extend(self.parser.parse_buffer(piece) or ())
        return out
