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
- :func:`decode`, :class:`FrameSplitter` and :class:`StreamParser` are the receive side
  (:mod:`mavlink_dialect.fastcodec_parse`, imported here): whole unsigned frames of a hot
  type become messages that read as pymavlink's (instances of a subclass of its class,
  the header made only when read); anything else is pymavlink's to parse.
- :class:`Payload` (from :func:`payload_packer`) is one message packed once, without the
  pymavlink object: its payload bytes, framed per link by :func:`encode` (header, the
  link's sequence number, CRC) in the bytes ``msg.pack(codec)`` gives for the message built
  from the same fields.  A message sent on several links and logged is packed once:
  :func:`payload_of` packs a pymavlink message of a hot type, :func:`frame_payload` frames
  a payload for a link that does not sign, :func:`text_payload_packer` packs the types
  with text names (NAMED_VALUE_FLOAT, DEBUG_VECT) in the same way.

:data:`HOT` lists the types: the samples and commands of the HIL link, the law's status
and the telemetry streamed every loop.  Equality with pymavlink is property-tested on
random field values, sequence numbers and ids, signed and not, and on random streams cut
anywhere (``tests/unit/test_fastcodec*.py``); ``bench/bench_codec.py`` measures both.
"""

from __future__ import annotations

import inspect
import struct
from collections.abc import Callable, Iterable
from typing import Any

from mavlink_dialect import mavlink
from mavlink_dialect.fastcodec_parse import (
    ENABLED,
    HEADER_LEN,
    HOT,
    IFLAG_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    SIGNATURE_LEN,
    FrameSplitter,
    StreamParser,
    decode,
    hot_classes,
    mcrf4xx,
)

__all__ = ["ENABLED", "HEADER_LEN", "HOT", "IFLAG_SIGNED", "MAGIC_V1", "MAGIC_V2",
           "SIGNATURE_LEN", "Codec", "FrameSplitter", "Payload", "StreamParser", "TextCodec",
           "crc16", "decode", "encode", "frame_all", "frame_payload", "packer", "payload_of",
           "payload_packer", "text_payload_of", "text_payload_packer"]

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def crc16(data: bytes) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25 CRC) of ``data``."""
    return mcrf4xx(data, 0xFFFF)


class Codec:
    """The compiled packer of one message type.

    Its functions (``values``, ``fill``, ``frame``, ``payload``: :func:`_compile`) are
    compiled at their first use, so that a process compiles only the types it sends (a
    process start pays no compilation for the others).
    """

    __slots__ = ("cls", "msg_id", "crc_extra", "struct", "size", "values", "fill",
                 "frame", "payload", "id_low", "id_high")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msg_id = cls.id
        self.crc_extra = bytes((cls.crc_extra,))
        self.struct = cls.unpacker
        self.size = cls.unpacker.size
        self.id_low, self.id_high = cls.id & 0xFFFF, cls.id >> 16

    def __getattr__(self, name: str) -> Any:
        """Compile the functions at the first read of one (a slot not yet set)."""
        if name not in _COMPILED:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        self.values, self.fill, self.frame, self.payload = _compile(self)
        return getattr(self, name)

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

    __slots__ = ("cls", "msg_id", "crc_extra", "id_low", "id_high", "payload", "of")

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
        # of(m): a message's fields as its pack() takes them (text: the raw bytes it keeps).
        fields = ", ".join(f"m._{n}_raw" if t == "char" else f"m.{n}"
                           for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True))
        source = (f"def payload(*f):\n"
                  f"    return Payload(CODEC, pack({order}).rstrip(ZERO) or ZERO, f)\n"
                  f"def of(m):\n"
                  f"    return payload({fields})\n")
        scope: dict[str, Any] = {"pack": cls.unpacker.pack, "ZERO": b"\0",
                                 "Payload": Payload, "CODEC": self}
        exec(compile(source, f"<fastcodec {cls.msgname}>", "exec"), scope)  # noqa: S102
        self.payload: Callable[..., Payload] = scope["payload"]
        self.of: Callable[[Any], Payload] = scope["of"]
        """The :class:`Payload` of a message of this type: ``msg.pack``'s frame."""


def text_payload_packer(name: str) -> Callable[..., Any]:
    """``payload(*fields)`` of a type with text fields (:class:`TextCodec`).

    A :class:`Payload` whose frame is ``msg.pack``'s for ``cls(*fields)`` (text as bytes);
    with ``BA_FASTCODEC=0`` the message class itself (as :func:`payload_packer`).
    """
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    return TextCodec(cls).payload if ENABLED else cls


TEXT_CODECS: dict[int, TextCodec] = {
    cls.id: TextCodec(cls) for cls in hot_classes(HOT, text=True)
    if "char" in cls.fieldtypes} if ENABLED else {}
"""Message id -> the packer of a hot type with text (NAMED_VALUE_FLOAT, DEBUG_VECT)."""


def text_payload_of(msg: Any) -> Payload | None:
    """``msg`` (a pymavlink message of a hot type with text) packed once; None otherwise.

    Its frame is ``msg.pack``'s (the text as the message keeps it, ``_name_raw`` ...).
    """
    if type(msg) is Payload:
        return None
    c = TEXT_CODECS.get(getattr(type(msg), "id", None))  # type: ignore[arg-type]
    return None if c is None else c.of(msg)


_COMPILED = frozenset(("values", "fill", "frame", "payload"))


def _compile(c: Codec) -> tuple[Any, Any, Any, Any]:
    """The generated functions of one message type.

    ``values(msg)`` (wire order, arrays expanded), ``fill(msg, t)``,
    ``frame(codec, *fields)``, ``payload(*fields)`` (the fields as the message class
    takes them; ``payload`` gives a :class:`Payload`).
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
        f"    return body + crc_pack(mcrf(body[1:] + EXTRA, 0xFFFF))\n"
        f"def payload({args}):\n"  # Payload(CODEC, data) without the call of __init__
        f"    p = new(Payload)\n"
        f"    p.codec, p.fields = CODEC, None\n"
        f"    p.data = pack({', '.join('f_' + w for w in wire)}).rstrip(ZERO) or ZERO\n"
        f"    return p\n")
    scope: dict[str, Any] = {"pack": c.struct.pack, "ZERO": b"\0", "header": _HEADER.pack,
                             "MAGIC": MAGIC_V2, "crc_pack": _CRC.pack, "mcrf": mcrf4xx,
                             "EXTRA": c.crc_extra, "Payload": Payload, "CODEC": c,
                             "new": object.__new__,
                             **{f"DEFAULT_{name}": d for name, d in defaults.items()}}
    exec(compile(source, f"<fastcodec {cls.msgname}>", "exec"), scope)  # noqa: S102
    return scope["values"], scope["fill"], scope["frame"], scope["payload"]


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


CODECS: dict[int, Codec] = {cls.id: Codec(cls) for cls in hot_classes(HOT)} if ENABLED else {}
"""Message id -> its compiled codec (``BA_FASTCODEC=0``: none, every frame pymavlink's)."""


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
    frame = body + _crc_pack(mcrf4xx(body[1:] + c.crc_extra, 0xFFFF))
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
    return body + _crc_pack(mcrf4xx(body[1:] + c.crc_extra, 0xFFFF))


def frame_all(codec: Any, msgs: Iterable[Any]) -> bytes:
    """The frames of ``msgs`` joined (one write): :func:`encode` of each, in order."""
    if codec.signing.sign_outgoing:
        return b"".join([encode(codec, m) for m in msgs])
    return b"".join([frame_payload(codec, m) if type(m) is Payload else encode(codec, m)
                     for m in msgs])


_header_pack = _HEADER.pack
_crc_pack = _CRC.pack
