"""The receive side of the fast codec: hot frames decoded without pymavlink's generic loop.

Each hot message type (:data:`HOT`) gets one decoder compiled at import from its dialect
class (field order, types, array lengths, CRC_EXTRA: the XML's): one CRC call over the
frame and CRC_EXTRA, one ``struct`` unpack into locals, and one message object given its
frame and its fields by plain attribute stores (no dict built, no header object: about
1 us a frame against pymavlink's 7-10).  The object is an instance of a subclass of the
pymavlink class
(:func:`decoded_class`): the same fields (arrays as lists), ``get_type()``,
``get_msgId()``, ``get_srcSystem()`` ..., ``get_msgbuf()`` (the frame, a ``bytearray``),
``to_dict()``, ``==`` and ``isinstance`` as the message pymavlink's ``MAVLink.decode``
builds; the header object, ``_payload`` and ``_crc`` are made from the frame the first
time they are read.

- :func:`decode` decodes one whole unsigned MAVLink 2 frame of a hot type (None for
  anything else, or a bad length or CRC: pymavlink's parser then reports it as always).
- :class:`FrameSplitter` cuts a byte stream into whole frames and the bytes between them.
- :class:`StreamParser` is a stream's parser: hot frames here, everything else in order to
  pymavlink's parser (whose state and BAD_DATA counts stay what they would be alone); data
  that starts with whole hot frames (the usual TCP read) is decoded in place, unsplit.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from typing import Any

from mavlink_dialect import mavlink
from mavlink_dialect.frames import IFLAG_SIGNED, MAGIC_V1, MAGIC_V2, SIGNATURE_LEN, V2_OVERHEAD

HEADER_LEN = V2_OVERHEAD - 2
"""A MAVLink 2 header: magic, len, incompat, compat, seq, sys, comp, msgid[3]."""
HOT: tuple[str, ...] = (
    "HEARTBEAT", "ATTITUDE_QUATERNION", "ATTITUDE", "ATTITUDE_TARGET", "HIL_STATE_QUATERNION",
    "HIL_ACTUATOR_CONTROLS", "HIL_SENSOR", "BA_CONTROLLER_STATUS", "SET_ATTITUDE_TARGET",
    "ACTUATOR_OUTPUT_STATUS", "NAMED_VALUE_FLOAT", "DEBUG_VECT", "SYS_STATUS", "ALTITUDE",
    "VFR_HUD", "EXTENDED_SYS_STATE", "MANUAL_CONTROL", "RC_CHANNELS", "TIMESYNC",
    "SYSTEM_TIME", "BA_LOCKSTEP", "ESC_STATUS", "ESC_INFO",
)
"""The message types of the fast path (those of them the dialect has).  Packing
(:mod:`mavlink_dialect.fastcodec`) takes those without text; decoding also those whose
only arrays are text (NAMED_VALUE_FLOAT, DEBUG_VECT: the name as pymavlink gives it)."""

ENABLED = os.environ.get("BA_FASTCODEC", "1") != "0"
"""``BA_FASTCODEC=0`` in the environment leaves every frame to pymavlink (a process then
runs as before the fast codec, to compare the two; ``bench/bench_codec.py`` measures both
in one process)."""

Mcrf = Callable[[Any, int], int]


def _mcrf4xx_py(data: Any, crc: int) -> int:
    """CRC-16/MCRF4XX of ``data`` continued from ``crc`` (pymavlink's X.25 CRC)."""
    x = mavlink.x25crc()
    x.crc = crc
    x.accumulate(bytes(data))
    return int(x.crc)


mcrf4xx: Mcrf
try:
    import fastcrc

    mcrf4xx = fastcrc.crc16.mcrf4xx
except ImportError:  # pragma: no cover - fastcrc ships with pymavlink's extras
    mcrf4xx = _mcrf4xx_py


def hot_classes(names: Iterable[str] = HOT, *, text: bool = False) -> list[Any]:
    """The dialect's message classes of ``names`` that the fast path serves (no char field).

    ``text``: also those whose char fields are their only arrays (the decoders take them).
    """
    out = []
    for name in names:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message", None)
        if cls is None:
            continue
        if "char" not in cls.fieldtypes or (text and _only_text_arrays(cls)):
            out.append(cls)
    return out


def _only_text_arrays(cls: Any) -> bool:
    """True when every array field of ``cls`` is text (``char[N]``)."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    return all(types[name] == "char" or n == 0
               for name, n in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))


class _FromFrame:
    """A pymavlink instance attribute made from the frame at first read, then kept."""

    def __init__(self, make: Callable[[Any], Any]) -> None:
        self.make = make
        self.name = ""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.make(obj)  # no __set__: the dict wins next
        return value


def _header_of(m: Any) -> Any:
    buf = m._msgbuf
    return mavlink.MAVLink_header(type(m).id, 0, buf[3], buf[1], buf[4], buf[5], buf[6])


def _get_header(self: Any) -> Any:
    h = self._hdr
    if h is None:
        h = self._hdr = _header_of(self)
    return h


def _set_header(self: Any, header: Any) -> None:
    self._hdr = header


def _get_srcSystem(self: Any) -> int:  # noqa: N802 - pymavlink's names
    h = self._hdr  # once made (or set), the header is what pymavlink reads
    return int(self._msgbuf[5] if h is None else h.srcSystem)


def _get_srcComponent(self: Any) -> int:  # noqa: N802
    h = self._hdr
    return int(self._msgbuf[6] if h is None else h.srcComponent)


def _get_seq(self: Any) -> int:
    h = self._hdr
    return int(self._msgbuf[4] if h is None else h.seq)


def _get_msgId(self: Any) -> int:  # noqa: N802
    h = self._hdr
    return int(type(self).id if h is None else h.msgId)


def _reduce(self: Any) -> tuple[Any, ...]:
    """Pickle (copy, spawn) as the pymavlink message itself, its class and full state.

    So that it loads anywhere, with the fast codec off too.
    """
    state = {name: getattr(self, name) for name in _PYMAVLINK_STATE}
    state.update((k, v) for k, v in vars(self).items() if k != "_hdr")
    return _pymavlink_message, (type(self).__bases__[0], state)


_PYMAVLINK_STATE = ("_header", "_payload", "_msgbuf", "_crc", "_fieldnames", "_type",
                    "_signed", "_link_id", "_instances", "_instance_field", "_instance_offset")
"""The instance attributes pymavlink's decode sets besides the fields."""


def _pymavlink_message(cls: type, state: dict[str, Any]) -> Any:
    m = cls.__new__(cls)
    m.__dict__.update(state)
    return m


def decoded_class(cls: Any) -> type:
    """The subclass of pymavlink message class ``cls`` that :func:`decode` builds.

    Its instances hold the fields and ``_msgbuf``; pymavlink's other instance attributes
    are class constants (``_type``, ``_fieldnames``, ``_signed`` False ...) or made from
    the frame when read (``_header``, ``_payload``, ``_crc``); any of them may be set, and
    a header set or made is the one ``get_srcSystem()`` ... read, as pymavlink's.
    """
    ns: dict[str, Any] = {
        "__module__": __name__, "__qualname__": f"decoded.{cls.__name__}",
        "__doc__": f"{cls.msgname} as decoded by the fast codec (a {cls.__name__}).",
        "_type": cls.msgname, "_fieldnames": cls.fieldnames, "_signed": False,
        "_link_id": None, "_instances": None, "_instance_field": cls.instance_field,
        "_instance_offset": cls.instance_offset,
        "_hdr": None, "_header": property(_get_header, _set_header),
        "_payload": _FromFrame(lambda m: m._msgbuf[6:-2]),  # as pymavlink's decode slices
        "_crc": _FromFrame(lambda m: m._msgbuf[-2] | m._msgbuf[-1] << 8),
        "get_msgId": _get_msgId, "get_srcSystem": _get_srcSystem,
        "get_srcComponent": _get_srcComponent, "get_seq": _get_seq, "__reduce__": _reduce,
    }
    return type(cls.__name__, (cls,), ns)


Decoder = Callable[[Any, int, int, int], Any]
"""``decoder(data, pos, stop, mlen)``: the message of the frame ``data[pos:stop]`` (its
header already checked: MAVLink 2, unsigned, this type, ``stop - pos == mlen + 12``), or
None when its CRC does not check."""


def _first_use(cls: Any) -> Decoder:
    """A decoder that compiles the real one at its first call and hands over to it.

    So a process compiles only the types it receives.
    """

    def decoder(data: Any, pos: int, stop: int, mlen: int) -> Any:
        real = DECODERS[cls.id] = _compile(cls)
        return real(data, pos, stop, mlen)
    return decoder


def _compile(cls: Any) -> Decoder:
    """The generated decoder of one message type (see :data:`Decoder`)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    names: dict[str, str] = {}
    k = 0
    for name in cls.ordered_fieldnames:  # wire order: the struct's
        n = 0 if types[name] == "char" else lengths[name]  # text: one bytes value ("Ns")
        local = [f"f{k + i}" for i in range(max(n, 1))]
        names[name] = local[0] if n == 0 else f"[{', '.join(local)}]"
        k += len(local)
    targets = ", ".join(f"f{i}" for i in range(k))
    stores = ""
    for name in cls.fieldnames:
        if types[name] == "char":  # as pymavlink's decode and the class's __init__
            stores += (f"    m._{name}_raw = raw = {names[name]}.rstrip(ZERO)\n"
                       f"    m.{name} = raw.split(ZERO, 1)[0].decode('ascii', errors='replace')\n")
        else:
            stores += f"    m.{name} = {names[name]}\n"
    size = cls.unpacker.size
    source = (
        "def decoder(data, pos, stop, mlen):\n"
        "    if mcrf(data[pos + 1:stop - 2] + EXTRA, 0xFFFF) != "
        "data[stop - 2] | data[stop - 1] << 8:\n"
        "        return None\n"
        f"    if mlen >= {size}:\n"
        f"        {targets}, = unpack_from(data, pos + {HEADER_LEN})\n"
        "    else:\n"
        f"        {targets}, = unpack(data[pos + {HEADER_LEN}:stop - 2] + ZEROS[{size} - mlen])\n"
        "    m = new(CLS)\n"
        "    m._msgbuf = bytearray(data[pos:stop])\n"
        f"{stores}"
        "    return m\n")
    scope: dict[str, Any] = {"mcrf": mcrf4xx, "EXTRA": bytes((cls.crc_extra,)),
                             "unpack_from": cls.unpacker.unpack_from,
                             "unpack": cls.unpacker.unpack,
                             "ZEROS": [bytes(i) for i in range(size + 1)],
                             "new": object.__new__, "CLS": DECODED[cls.id], "ZERO": b"\0"}
    exec(compile(source, f"<fastcodec decode {cls.msgname}>", "exec"), scope)  # noqa: S102
    decoder: Decoder = scope["decoder"]
    return decoder


DECODED: dict[int, type] = {cls.id: decoded_class(cls) for cls in hot_classes(text=True)} \
    if ENABLED else {}
"""Message id -> the class of its decoded messages (:func:`decoded_class`)."""
DECODERS: dict[int, Decoder] = {cls.id: _first_use(cls) for cls in hot_classes(text=True)} \
    if ENABLED else {}
"""Message id -> its decoder (compiled at the first frame of the type)."""


def decode(frame: bytes | bytearray | memoryview) -> Any | None:
    """The message of one whole unsigned MAVLink 2 frame of a hot type; None otherwise.

    None also for a frame whose length or CRC does not check: pymavlink's parser then
    reports it as it always has.
    """
    if type(frame) is not bytes and type(frame) is not bytearray:
        frame = bytes(frame)  # a memoryview ...
    n = len(frame)
    if n < HEADER_LEN + 2 or frame[0] != MAGIC_V2 or frame[2] != 0:
        return None
    decoder = DECODERS.get(frame[7] | frame[8] << 8 | frame[9] << 16)
    mlen = frame[1]
    if decoder is None or n != HEADER_LEN + mlen + 2:
        return None
    return decoder(frame, 0, n, mlen)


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

    def parse(self, data: bytes | bytearray | memoryview) -> list[Any]:
        """The messages completed by ``data``, in stream order."""
        out: list[Any] = []
        pos = 0
        if type(data) is not bytes:
            data = bytes(data)  # a bytearray or memoryview: sliced as bytes below
        if not self.splitter._buf:  # nothing held back: whole hot frames decode in place
            end = len(data)
            get = DECODERS.get
            while end - pos >= HEADER_LEN + 2 and data[pos] == MAGIC_V2 \
                    and data[pos + 2] == 0:
                mlen = data[pos + 1]
                stop = pos + HEADER_LEN + 2 + mlen
                decoder = get(data[pos + 7] | data[pos + 8] << 8 | data[pos + 9] << 16)
                if decoder is None or stop > end:
                    break
                msg = decoder(data, pos, stop, mlen)
                if msg is None:  # a bad CRC: pymavlink's, through the splitter
                    break
                out.append(msg)
                pos = stop
            if pos == end:
                return out
            if pos:
                data = data[pos:]
        parser = self.parser
        for is_frame, piece in self.splitter.feed(data):
            msg = decode(piece) if is_frame else None
            if msg is not None:
                out.append(msg)
            else:
                out.extend(parser.parse_buffer(piece) or ())
        return out

