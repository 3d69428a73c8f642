"""The fast codec gives pymavlink's bytes and pymavlink's message objects (issue 15, item 1)."""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.links import encode_frame, make_codec

NEEDS_CODEC = pytest.mark.skipif(not fastcodec.ENABLED, reason="BA_FASTCODEC=0: no fast codec")

INTS = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-2**15, 2**15 - 1),
        "uint16_t": (0, 2**16 - 1), "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
        "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}


def signed_codec() -> Any:
    """A codec that signs what it packs (a fixed key, link 1, timestamp 1000)."""
    codec = make_codec(1, 1)
    codec.signing.sign_outgoing = True
    codec.signing.secret_key = bytes(range(32))
    codec.signing.link_id, codec.signing.timestamp = 1, 1000
    return codec


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def value(kind: str) -> st.SearchStrategy[Any]:
    if kind in INTS:
        lo, hi = INTS[kind]
        return st.one_of(st.just(0), st.integers(lo, hi))
    if kind == "float":
        return st.one_of(st.just(0.0), st.floats(width=32, allow_nan=False))
    return st.one_of(st.just(0.0), st.floats(allow_nan=False))


def message(c: fastcodec.Codec) -> st.SearchStrategy[Any]:
    cls = c.cls
    fields = []
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    for kind, n in zip(cls.fieldtypes, (lengths[f] for f in cls.fieldnames), strict=True):
        fields.append(st.lists(value(kind), min_size=n, max_size=n) if n else value(kind))
    return st.tuples(*fields).map(lambda vals: cls(*vals))


def same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def state(msg: Any) -> dict[str, Any]:
    """What pymavlink's decode sets on a message, read through its attributes."""
    slow_keys = vars(make_codec(1, 1).decode(bytearray(msg.get_msgbuf())))
    out = {key: getattr(msg, key) for key in slow_keys}
    out["_header"] = vars(out["_header"])
    return out


def interface(msg: Any) -> dict[str, Any]:
    """What callers read of a message through pymavlink's methods."""
    return {"type": msg.get_type(), "id": msg.get_msgId(), "system": msg.get_srcSystem(),
            "component": msg.get_srcComponent(), "seq": msg.get_seq(),
            "buf": msg.get_msgbuf(), "payload": msg.get_payload(), "crc": msg.get_crc(),
            "fields": msg.get_fieldnames(), "signed": msg.get_signed(),
            "link": msg.get_link_id(), "dict": msg.to_dict(), "str": str(msg),
            "header": vars(msg.get_header())}


@NEEDS_CODEC
def test_the_hot_types_are_compiled() -> None:
    names = {c.cls.msgname for c in fastcodec.CODECS.values()}
    assert {"ATTITUDE_QUATERNION", "HIL_STATE_QUATERNION", "HIL_ACTUATOR_CONTROLS",
            "ATTITUDE_TARGET", "BA_CONTROLLER_STATUS", "HEARTBEAT"} <= names
    assert "NAMED_VALUE_FLOAT" not in names  # a char field: pymavlink's


@pytest.mark.parametrize("msg_id", sorted(fastcodec.CODECS))
@settings(max_examples=15, deadline=None)
@given(data=st.data(), seq=st.integers(0, 255), system=st.integers(1, 255),
       component=st.integers(0, 255))
def test_frames_and_messages_equal_pymavlinks(msg_id: int, data: st.DataObject, seq: int,
                                              system: int, component: int) -> None:
    c = fastcodec.CODECS[msg_id]
    msg = data.draw(message(c))
    ours, theirs = make_codec(system, component), make_codec(system, component)
    ours.seq = theirs.seq = seq
    frame = fastcodec.encode(ours, msg)
    assert frame == encode_frame(theirs, msg)
    assert ours.seq == theirs.seq == (seq + 1) % 256
    fast = fastcodec.decode(frame)
    slow = make_codec(1, 1).decode(bytearray(frame))
    assert fast is not None and isinstance(fast, type(slow)) and type(fast).id == msg_id
    first = interface(fast)  # read from the frame (before the header is made)
    a, b = state(fast), state(slow)
    assert a.keys() == b.keys()
    for key in a:
        assert same(a[key], b[key]), key
    for key, x in first.items():  # and read again, the header made: the same
        assert same(x, interface(slow)[key]) and same(x, interface(fast)[key]), key
    assert type(fast.get_msgbuf()) is bytearray and fast == slow and slow == fast


def test_what_is_not_fast_is_left_to_pymavlink() -> None:
    codec = make_codec(1, 1)
    text = mavlink.MAVLink_statustext_message(6, b"hello")
    assert fastcodec.decode(encode_frame(codec, text)) is None  # not a hot type
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
    frame = bytearray(fastcodec.encode(codec, hb))
    frame[-1] ^= 0xFF
    assert fastcodec.decode(frame) is None  # bad CRC
    assert fastcodec.decode(frame[:-3]) is None  # cut short
    codec.signing.sign_outgoing = True  # signing: pymavlink packs (and advances seq)
    codec.signing.secret_key = bytes(32)
    codec.signing.link_id, codec.signing.timestamp = 1, 1
    seq = codec.seq
    signed = fastcodec.encode(codec, hb)
    assert signed[2] & 1 and len(signed) == len(frame) + 13 and codec.seq == seq + 1
    assert fastcodec.decode(signed) is None


@given(st.lists(st.sampled_from(["hb", "att", "junk", "text"]), max_size=12),
       st.integers(1, 40))
def test_the_splitter_cuts_frames_and_keeps_the_rest_in_order(kinds: list[str],
                                                              chunk: int) -> None:
    codec = make_codec(1, 1)
    parts = []
    for kind in kinds:
        if kind == "hb":
            parts.append((True, encode_frame(codec, mavlink.MAVLink_heartbeat_message(
                2, 12, 0, 0, 4, 3))))
        elif kind == "att":
            parts.append((True, encode_frame(codec, mavlink.MAVLink_attitude_quaternion_message(
                5, _f32(0.5), 0.5, 0.5, 0.5, 0.1, 0.2, 0.3))))
        elif kind == "text":
            parts.append((True, encode_frame(codec, mavlink.MAVLink_statustext_message(
                6, b"x" * 20))))
        else:
            parts.append((False, b"\x01\x02\x03"))
    stream = b"".join(p for _, p in parts)
    splitter = fastcodec.FrameSplitter()
    got: list[tuple[bool, bytes]] = []
    for i in range(0, len(stream), chunk):
        got += splitter.feed(stream[i:i + chunk])
    joined: list[tuple[bool, bytes]] = []
    for is_frame, piece in got:  # garbage may come in several pieces
        if joined and not is_frame and not joined[-1][0]:
            joined[-1] = (False, joined[-1][1] + piece)
        else:
            joined.append((is_frame, piece))
    expect: list[tuple[bool, bytes]] = []
    for is_frame, piece in parts:
        if expect and not is_frame and not expect[-1][0]:
            expect[-1] = (False, expect[-1][1] + piece)
        else:
            expect.append((is_frame, piece))
    assert joined == expect


@NEEDS_CODEC
@settings(max_examples=30, deadline=None)
@given(data=st.data(), seq=st.integers(0, 255))
def test_a_packer_gives_the_frame_of_the_message_it_does_not_build(data: st.DataObject,
                                                                   seq: int) -> None:
    for name in ("ATTITUDE_QUATERNION", "HIL_ACTUATOR_CONTROLS", "SET_ATTITUDE_TARGET"):
        c = fastcodec.CODECS[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
        msg = data.draw(message(c))
        ours, theirs = make_codec(3, 1), make_codec(3, 1)
        ours.seq = theirs.seq = seq
        fields = [getattr(msg, f) for f in c.cls.fieldnames]
        assert fastcodec.packer(name)(ours, *fields) == encode_frame(theirs, msg)
        assert ours.seq == theirs.seq
