"""The fast receive side reads as pymavlink's on any stream, cut anywhere (issue 15, item 1)."""

from __future__ import annotations

import copy
import pickle
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_fastcodec import message, same, signed_codec

from mavlink_dialect import fastcodec, fastcodec_parse, mavlink
from mavlink_dialect.links import encode_frame, make_codec

#: These test the fast codec itself: with ``BA_FASTCODEC=0`` there is none to test.
pytestmark = pytest.mark.skipif(not fastcodec.ENABLED, reason="BA_FASTCODEC=0: no fast codec")

HOT_IDS = sorted(fastcodec.CODECS)


@st.composite
def pieces(draw: st.DrawFn) -> bytes:
    """One piece of a stream: a hot frame (maybe corrupted), another type's frame, a signed
    one, a MAVLink 1 one, or garbage."""
    kind = draw(st.sampled_from(["hot", "hot", "hot", "bad_crc", "other", "signed", "v1",
                                 "junk", "cut", "flags", "magic"]))
    seq = draw(st.integers(0, 255))
    if kind == "magic":  # a start byte, a length and little else: a frame that never ends
        return bytes([draw(st.sampled_from([0xFD, 0xFE])), draw(st.integers(0, 255)),
                      draw(st.integers(0, 3))])
    if kind in ("hot", "bad_crc", "signed", "v1", "cut", "flags"):
        ids = [i for i in HOT_IDS if i < 256] if kind == "v1" else HOT_IDS  # 8-bit in v1
        msg = draw(message(fastcodec.CODECS[draw(st.sampled_from(ids))]))
        codec = signed_codec() if kind == "signed" else make_codec(draw(st.integers(1, 255)),
                                                                   draw(st.integers(0, 255)))
        codec.seq = seq
        frame = bytearray(msg.pack(codec, force_mavlink1=kind == "v1"))
        if kind == "bad_crc":
            frame[-1] ^= 0x5A
        if kind == "cut":
            frame = frame[:draw(st.integers(1, len(frame) - 1))]
        if kind == "flags":  # an incompatibility flag nobody knows
            frame[2] |= 0x04
        return bytes(frame)
    if kind == "other":
        codec = make_codec(1, 1)
        codec.seq = seq
        return encode_frame(codec, mavlink.MAVLink_statustext_message(
            6, draw(st.binary(min_size=1, max_size=50)).replace(b"\0", b"x")))
    return draw(st.binary(min_size=1, max_size=8))


def seen(msg: Any) -> tuple[Any, ...]:
    """Everything a caller may read of a message: fields, frame, header, payload, CRC."""
    h = getattr(msg, "_header", None)
    header = None if h is None else (h.msgId, h.incompat_flags, h.compat_flags, h.mlen, h.seq,
                                     h.srcSystem, h.srcComponent)
    fields = None if msg.get_type() == "BAD_DATA" else [
        (k, repr(v)) for k, v in sorted(msg.to_dict().items())]
    return (msg.get_type(), bytes(msg.get_msgbuf()), msg.get_srcSystem(),
            msg.get_srcComponent(), msg.get_seq(), msg.get_msgId(), fields, header,
            bytes(getattr(msg, "_payload", b"") or b""), getattr(msg, "_crc", None),
            msg.get_signed() if hasattr(msg, "get_signed") else None, str(msg))


def reference(stream: bytes, cuts: list[int]) -> list[Any]:
    """The stream as pymavlink alone parses it, chunk by chunk (no code of ours between)."""
    parser = make_codec(1, 1)
    return [m for chunk in chunks(stream, cuts) for m in parser.parse_buffer(chunk) or ()]


def chunks(stream: bytes, cuts: list[int]) -> list[bytes]:
    bounds = [0, *sorted({c % (len(stream) + 1) for c in cuts}), len(stream)]
    return [stream[a:b] for a, b in zip(bounds, bounds[1:], strict=False)]


@settings(max_examples=300, deadline=None)
@given(st.lists(pieces(), max_size=10), st.lists(st.integers(0, 10_000), max_size=4),
       st.sampled_from([bytes, bytearray, memoryview]))
def test_a_stream_parses_as_pymavlink_parses_it(parts: list[bytes], cuts: list[int],
                                                 kind: type) -> None:
    """Any data (bytes, or the buffers a transport may hand over), cut anywhere."""
    stream = b"".join(parts)
    parser = fastcodec.StreamParser(make_codec(1, 1))
    got = [m for chunk in chunks(stream, cuts) for m in parser.parse(kind(chunk))]
    assert [seen(m) for m in got] == [seen(m) for m in reference(stream, cuts)]
    for frame in parts:
        one = fastcodec.decode(kind(frame))
        assert one is None or seen(one) == seen(make_codec(1, 1).decode(bytearray(frame)))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(HOT_IDS), st.data()), min_size=1, max_size=8),
       st.lists(st.integers(0, 10_000), max_size=3))
def test_whole_hot_frames_parse_as_pymavlink_parses_them(kinds: list[tuple[int, Any]],
                                                         cuts: list[int]) -> None:
    codec = make_codec(7, 25)
    frames = [encode_frame(codec, data.draw(message(fastcodec.CODECS[i]))) for i, data in kinds]
    stream = b"".join(frames)
    parser = fastcodec.StreamParser(make_codec(1, 1))
    got = [m for chunk in chunks(stream, cuts) for m in parser.parse(chunk)]
    theirs = make_codec(1, 1).parse_buffer(stream)
    assert [seen(m) for m in got] == [seen(m) for m in theirs]
    assert all(type(m) is fastcodec_parse.DECODED[m.get_msgId()] for m in got)


def decoded(msg: Any, system: int = 3, component: int = 1) -> Any:
    codec = make_codec(system, component)
    codec.seq = 200
    fast = fastcodec.decode(encode_frame(codec, msg))
    assert fast is not None
    return fast


def test_a_decoded_message_pickles_and_copies_as_pymavlinks() -> None:
    """As the message pymavlink decodes, with what was set on it since (so it loads in a
    process without the fast codec too)."""
    fast = decoded(mavlink.MAVLink_attitude_quaternion_message(5, 1.0, 0.0, 0.0, 0.0,
                                                               0.1, 0.2, 0.3))
    slow = make_codec(1, 1).decode(bytearray(fast.get_msgbuf()))
    fast._link_id = 4
    for back in (pickle.loads(pickle.dumps(fast)), copy.copy(fast), copy.deepcopy(fast)):
        assert type(back) is type(slow) and back == fast and back.get_link_id() == 4
        assert vars(back).keys() == vars(slow).keys() and back.rollspeed == fast.rollspeed
        assert back.get_msgbuf() == fast.get_msgbuf() and back.get_seq() == 200


def test_a_header_set_on_a_decoded_message_is_the_one_read() -> None:
    """As tests and tools set ``_header`` on pymavlink messages; and a header read once is
    the same object, its changes seen."""
    fast = decoded(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    assert (fast.get_srcSystem(), fast.get_srcComponent(), fast.get_seq()) == (3, 1, 200)
    header = fast.get_header()
    assert header is fast._header and header.mlen == fast.get_msgbuf()[1]
    header.seq = 9
    assert fast.get_seq() == 9
    fast._header = mavlink.MAVLink_header(fast.id, srcSystem=8, srcComponent=190)
    assert (fast.get_srcSystem(), fast.get_srcComponent(), fast.get_msgId()) == (8, 190, 0)


def test_a_decoded_message_packs_again_as_pymavlinks() -> None:
    """Forwarded or re-signed (pymavlink's ``pack`` sets the header, payload and buffer),
    and with a field changed, a decoded message packs as pymavlink's decoded one."""
    msg = mavlink.MAVLink_hil_actuator_controls_message(1234, [0.5] * 4 + [0.0] * 12, 129, 1)
    frame = encode_frame(make_codec(1, 1), msg)
    fast, slow = fastcodec.decode(frame), make_codec(1, 1).decode(bytearray(frame))
    assert fast is not None
    fast.mode = slow.mode = 0
    for codec_of in (lambda: make_codec(5, 6), signed_codec):
        a, b = codec_of(), codec_of()
        assert fast.pack(a) == slow.pack(b)
        assert fast.get_msgbuf() == slow.get_msgbuf() and fast.get_crc() == slow.get_crc()
        assert fast.get_header().seq == slow.get_header().seq == 0
    assert same(fast.controls, slow.controls) and fast.mode == 0


def test_a_signed_frame_between_hot_frames_is_cut_at_its_signature() -> None:
    """The 13 signature bytes belong to the signed frame: the next frame starts after them."""
    plain, signed = make_codec(1, 1), signed_codec()
    hot = mavlink.MAVLink_attitude_quaternion_message(1, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3)
    stream = encode_frame(plain, hot) + hot.pack(signed) + encode_frame(plain, hot)
    got = fastcodec.StreamParser(make_codec(1, 1)).parse(stream)
    assert [seen(m) for m in got] == [seen(m) for m in reference(stream, [])]
    assert [m.get_type() for m in got] == ["ATTITUDE_QUATERNION"] * 3


def test_a_bad_crc_in_a_stream_is_pymavlinks_to_report() -> None:
    codec = make_codec(1, 1)
    good = encode_frame(codec, mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    bad = bytearray(encode_frame(codec, mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)))
    bad[-2] ^= 1
    after = encode_frame(codec, mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3))
    got = fastcodec.StreamParser(make_codec(1, 1)).parse(good + bytes(bad) + after)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "BAD_DATA", "HEARTBEAT"]
    assert [m.get_seq() for m in (got[0], got[2])] == [0, 2]


def test_codecs_compile_at_their_first_use() -> None:
    """A process compiles only the types it sends and receives; the first use gives the
    same bytes and message as every later one."""
    cls = mavlink.MAVLink_attitude_quaternion_message
    args = (5, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, [0.0] * 4)
    codec = fastcodec.Codec(cls)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        codec.nothing  # noqa: B018 - the read is the test
    frame = encode_frame(make_codec(1, 1), cls(*args))
    assert codec.frame(make_codec(1, 1), *args) == frame
    first = fastcodec_parse._first_use(cls)
    assert fastcodec_parse.DECODERS[cls.id] is not first
    fastcodec_parse.DECODERS[cls.id] = first
    msg = first(frame, 0, len(frame), frame[1])
    assert fastcodec_parse.DECODERS[cls.id] is not first  # the compiled one took its place
    assert seen(msg) == seen(fastcodec_parse.DECODERS[cls.id](frame, 0, len(frame), frame[1]))
