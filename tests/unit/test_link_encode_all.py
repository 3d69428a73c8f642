"""``Link.encode_all``: the bytes of ``Link.encode`` of each message joined, signed or not.

The messages mix fast-codec payloads (packed once, a text type among them) and pymavlink
messages (hot types, one with a field named ``id``, a text type and a type the fast codec
does not pack).  With ``BA_FASTCODEC=0`` the packers give pymavlink messages and every frame
is pymavlink's: this file run as a script checks that path in a child process.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from mavlink_dialect import fastcodec, mavlink
from mavlink_dialect.fastcodec import Payload
from mavlink_dialect.links import Link, make_codec
from mavlink_dialect.signing import ACCEPT, KeyFile, LinkSigning, now_timestamp

KEY = bytes(range(32))
SYSTEM, COMPONENT = 1, 51


def mixed(k: int) -> list[Any]:
    """Messages of every kind the links send, with values changing with ``k``."""
    attitude = fastcodec.payload_packer("ATTITUDE_QUATERNION")
    named = fastcodec.text_payload_packer("NAMED_VALUE_FLOAT")
    return [
        mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"sim: lift-off"),
        named(1000 + k, b"ROT1_RAD_S", 812.25 + k),
        mavlink.MAVLink_hil_sensor_message(
            7_000_000 + k, *([0.0] * 9), 954.6, 0.0, 500.0, 15.0, 6656, 0),
        attitude(7000 + k, 1.0, 0.0, 0.1 * k, 0.0, 0.5, -0.25, math.nan, [0.0] * 4),
        mavlink.MAVLink_named_value_float_message(1000 + k, b"ROT2_RAD_S", -0.0),
        mavlink.MAVLink_hil_actuator_controls_message(
            7_000_000 + k, [0.5 + 0.01 * k] * 4 + [0.0] * 12,
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 1),
    ]


def link(directory: Path, signed: bool, timestamp: int) -> Link:
    """A link as the simulator's; signing from ``timestamp`` with the key of :data:`KEY`."""
    if not signed:
        return Link("test", SYSTEM, COMPONENT)
    keys = KeyFile(directory / "key", KEY, timestamp)
    return Link("test", SYSTEM, COMPONENT, signing=LinkSigning(keys, link_id=3))


def pymavlink_frames(msgs: list[Any], seq: int) -> bytes:
    """pymavlink's own ``msg.pack`` of each message (a payload's message), from ``seq``."""
    codec = make_codec(SYSTEM, COMPONENT)
    codec.seq = seq
    out = []
    for m in msgs:
        out.append(bytes((m.message() if type(m) is Payload else m).pack(codec)))
        codec.seq = (codec.seq + 1) % 256
    return b"".join(out)


def check(directory: Path, signed: bool) -> None:
    """encode_all against joined encode over three calls across the sequence wrap."""
    # Far ahead of the clock: each frame's timestamp is the last one + 1 (the same bytes
    # from two links, whatever the time between their calls).
    timestamp = now_timestamp() + 10**12
    ours, theirs = link(directory, signed, timestamp), link(directory, signed, timestamp)
    ours.codec.seq = theirs.codec.seq = 253
    data = b""
    for k in range(3):
        msgs = mixed(k)
        got = ours.encode_all(iter(msgs))  # any iterable
        assert got == b"".join(theirs.encode(m) for m in msgs)
        assert ours.codec.seq == theirs.codec.seq == (253 + 6 * (k + 1)) % 256
        if not signed:
            assert got == pymavlink_frames(msgs, (253 + 6 * k) % 256)
        data += got
    parsed = make_codec(255, 0).parse_buffer(data)
    assert [m.get_type() for m in parsed] == [m.get_type() for k in range(3) for m in mixed(k)]
    assert [m.get_seq() for m in parsed] == [(253 + i) % 256 for i in range(18)]
    receiver = LinkSigning(KeyFile(directory / "receiver", KEY))
    verdicts = [receiver.check(m) for m in parsed]
    if signed:
        assert verdicts == [ACCEPT] * 18 and receiver.accepted == 18
    else:
        assert receiver.dropped["unsigned"] == 18


def test_encode_all_is_encode_of_each_unsigned(tmp_path: Path) -> None:
    check(tmp_path, signed=False)


def test_encode_all_is_encode_of_each_signed(tmp_path: Path) -> None:
    check(tmp_path, signed=True)


def test_a_link_whose_key_file_has_no_key_encodes_unsigned(tmp_path: Path) -> None:
    keyless = Link("test", SYSTEM, COMPONENT,
                   signing=LinkSigning(KeyFile(tmp_path / "key", None), link_id=3))
    msgs = mixed(0)
    assert keyless.encode_all(msgs) == pymavlink_frames(msgs, 0)


def test_encode_all_without_the_fast_codec(tmp_path: Path) -> None:
    """``BA_FASTCODEC=0`` (read at import): the same checks in a child process."""
    env = {**os.environ, "BA_FASTCODEC": "0"}
    done = subprocess.run([sys.executable, __file__, str(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["pymavlink", "unsigned", "signed"]


if __name__ == "__main__":
    assert not fastcodec.ENABLED and not fastcodec.CODECS
    assert all(type(m) is not Payload for m in mixed(0))  # the packers gave messages
    print("pymavlink")
    for signed in (False, True):
        check(Path(sys.argv[1]) / str(signed), signed)
        print("signed" if signed else "unsigned")
