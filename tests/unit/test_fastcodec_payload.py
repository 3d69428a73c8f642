"""Payloads packed once give pymavlink's frames on every link, signed or not (issue 15)."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_fastcodec import message, same, signed_codec

from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.links import encode_frame, make_codec

#: These test the fast codec itself: with ``BA_FASTCODEC=0`` there is none to test.
pytestmark = pytest.mark.skipif(not fastcodec.ENABLED, reason="BA_FASTCODEC=0: no fast codec")


def fields(msg: Any) -> list[Any]:
    """The arguments of the message's class, read back from the message."""
    return [getattr(msg, name) for name in type(msg).fieldnames]


@pytest.mark.parametrize("msg_id", sorted(fastcodec.CODECS))
@settings(max_examples=15, deadline=None)
@given(data=st.data(), seq=st.integers(0, 255), system=st.integers(1, 255),
       component=st.integers(0, 255))
def test_a_payload_frames_as_pymavlink_packs_the_message(msg_id: int, data: st.DataObject,
                                                         seq: int, system: int,
                                                         component: int) -> None:
    c = fastcodec.CODECS[msg_id]
    msg = data.draw(message(c))
    payload = fastcodec.payload_packer(c.cls.msgname)(*fields(msg))
    assert isinstance(payload, fastcodec.Payload) and payload.id == msg_id
    assert payload.get_type() == c.cls.msgname
    ours, theirs = make_codec(system, component), make_codec(system, component)
    ours.seq = theirs.seq = seq
    for _ in range(2):  # one payload, framed again with the next sequence number
        assert fastcodec.encode(ours, payload) == msg.pack(theirs)
        theirs.seq = (theirs.seq + 1) % 256
    assert ours.seq == theirs.seq
    back = payload.message()
    for name in type(msg).fieldnames:
        assert same(getattr(back, name), getattr(msg, name)), name
    assert encode_frame(make_codec(system, component), back) == \
        encode_frame(make_codec(system, component), msg)


def test_a_signed_link_signs_the_payloads_message() -> None:
    args = (1234, 0.5, 0.5, 0.5, 0.5, 0.1, 0.2, 0.3, [0.0] * 4)
    payload = fastcodec.payload_packer("ATTITUDE_QUATERNION")(*args)
    msg = mavlink.MAVLink_attitude_quaternion_message(*args)
    a, b = signed_codec(), signed_codec()
    frame = fastcodec.encode(a, payload)
    assert frame[2] & 1 and frame == encode_frame(b, msg) and a.seq == b.seq == 1


def test_a_type_that_is_not_hot_gets_its_message_class() -> None:
    assert fastcodec.payload_packer("STATUSTEXT") is mavlink.MAVLink_statustext_message


@pytest.mark.parametrize("msg_id", sorted(fastcodec.CODECS))
@settings(max_examples=10, deadline=None)
@given(data=st.data(), seq=st.integers(0, 255), system=st.integers(1, 255))
def test_a_message_packed_once_frames_on_each_link_as_pymavlink(msg_id: int,
                                                                data: st.DataObject,
                                                                seq: int, system: int) -> None:
    """``payload_of`` (the ground truth, the other built messages) and ``frame_payload``
    (the streams' framing on a link that does not sign) give ``msg.pack``'s bytes."""
    c = fastcodec.CODECS[msg_id]
    msg = data.draw(message(c))
    payload = fastcodec.payload_of(msg)
    assert payload is not None and payload.id == msg_id
    links = [make_codec(system, 1), make_codec(system, 2)]
    theirs = [make_codec(system, 1), make_codec(system, 2)]
    links[0].seq = theirs[0].seq = seq
    for ours, ref in zip(links, theirs, strict=True):  # one payload, two links
        assert fastcodec.frame_payload(ours, payload) == msg.pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert ours.seq == ref.seq


def test_payload_of_leaves_other_types_to_pymavlink() -> None:
    text = mavlink.MAVLink_statustext_message(6, b"hello", 0, 0)
    assert fastcodec.payload_of(text) is None


_FLOATS = st.floats(width=32, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(name=st.binary(max_size=12), t=st.integers(0, 2**32 - 1), t64=st.integers(0, 2**64 - 1),
       value=_FLOATS, xyz=st.tuples(_FLOATS, _FLOATS, _FLOATS), seq=st.integers(0, 255))
def test_text_payloads_frame_as_pymavlink(name: bytes, t: int, t64: int, value: float,
                                          xyz: tuple[float, float, float], seq: int) -> None:
    """NAMED_VALUE_FLOAT and DEBUG_VECT (a name of up to 10 bytes: longer is cut by the
    struct, shorter padded, as pymavlink does), unsigned and signed."""
    cases = ((fastcodec.text_payload_packer("NAMED_VALUE_FLOAT"),
              mavlink.MAVLink_named_value_float_message, (t, name, value)),
             (fastcodec.text_payload_packer("DEBUG_VECT"), mavlink.MAVLink_debug_vect_message,
              (name, t64, *xyz)))
    for packer, cls, args in cases:
        payload = packer(*args)
        assert payload.id == cls.id and payload.get_type() == cls.msgname
        ours, theirs = make_codec(1, 1), make_codec(1, 1)
        ours.seq = theirs.seq = seq
        assert fastcodec.frame_payload(ours, payload) == cls(*args).pack(theirs)
        theirs.seq = (theirs.seq + 1) % 256
        assert fastcodec.encode(ours, payload) == cls(*args).pack(theirs)
        signed = []
        for _ in range(2):
            codec = make_codec(1, 1)
            codec.signing.sign_outgoing = True
            codec.signing.secret_key = bytes(range(32))
            codec.signing.link_id, codec.signing.timestamp = 1, 1000
            signed.append(codec)
        frame = fastcodec.encode(signed[0], payload)
        assert frame[2] & 1 and frame == encode_frame(signed[1], cls(*args))


def test_a_text_codec_refuses_a_type_with_other_arrays() -> None:
    with pytest.raises(ValueError, match="arrays other than text"):
        fastcodec.text_payload_packer("SETUP_SIGNING")  # secret_key: uint8[32]
