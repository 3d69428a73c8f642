"""The fuzzer's frames are what they say: checked with pymavlink's own parser."""

from __future__ import annotations

from collections import Counter
from typing import Any

from mavlink_dialect import fuzz, mavlink
from mavlink_dialect.links import make_codec


def parse(data: bytes, key: bytes | None = None) -> list[Any]:
    codec = make_codec(1, 1)
    if key is not None:
        codec.signing.secret_key = key
    return list(codec.parse_buffer(data) or ())


def test_a_valid_frame_of_every_message_id_parses_as_that_message() -> None:
    fuzzer = fuzz.FrameFuzzer(3)
    assert {s.msg_id for s in fuzzer.specs} == set(mavlink.mavlink_map)
    for spec in fuzzer.specs:
        for _ in range(3):
            got = parse(fuzzer.valid(spec))
            assert [m.get_type() for m in got] == [spec.name]
            assert got[0].get_msgId() == spec.msg_id


def test_one_round_covers_every_message_id() -> None:
    fuzzer = fuzz.FrameFuzzer(4)
    assert {fuzzer.next_spec().msg_id for _ in fuzzer.specs} == set(mavlink.mavlink_map)


def test_each_kind_is_what_it_says() -> None:
    fuzzer = fuzz.FrameFuzzer(5)
    seen: Counter[tuple[str, str]] = Counter()
    for kind, frame in fuzzer.frames(4000):
        got = [m.get_type() for m in parse(frame)]
        outcome = "bad" if "BAD_DATA" in got else ("message" if got else "nothing")
        seen[kind, outcome] += 1
        if kind in ("valid", "oversized", "mavlink1", "foreign_signature"):
            assert outcome == "message", (kind, frame.hex())  # the CRC is right
        elif kind in ("bad_crc", "bad_flags"):
            assert outcome == "bad", (kind, frame.hex())
        elif kind == "truncated":
            assert outcome == "nothing", frame.hex()
        if kind == "mavlink1":
            assert frame[0] == 0xFE
    assert {k for k, _ in seen} == set(fuzz.KINDS)


def test_a_foreign_signature_is_a_real_signature_with_another_key() -> None:
    fuzzer = fuzz.FrameFuzzer(6)
    frames = [f for k, f in fuzzer.frames(2000) if k == "foreign_signature"]
    assert frames
    for frame in frames[:50]:
        assert frame[2] & 0x01  # signed flag
        good = parse(frame, key=fuzzer.foreign_key)
        assert [m.get_type() for m in good] != ["BAD_DATA"], frame.hex()
        assert "BAD_DATA" in [m.get_type() for m in parse(frame, key=bytes(32))] or \
            not parse(frame, key=bytes(32))


def test_extremes_are_in_the_fields() -> None:
    fuzzer = fuzz.FrameFuzzer(7)
    spec = next(s for s in fuzzer.specs if s.name == "BA_DISTURBANCE")
    values = [v for _ in range(300) for v in parse(fuzzer.valid(spec))[0].torque_nm]
    assert any(v != v for v in values)  # NaN
    assert any(abs(v) == float("inf") for v in values)
    assert any(abs(v) > 1e30 and abs(v) != float("inf") for v in values)
    unsigned = [parse(fuzzer.valid(spec))[0].target_system for _ in range(300)]
    assert {0, 1, 255} <= set(unsigned)


def test_the_same_seed_gives_the_same_frames() -> None:
    a = [f for _, f in fuzz.FrameFuzzer(8).frames(500)]
    b = [f for _, f in fuzz.FrameFuzzer(8).frames(500)]
    c = [f for _, f in fuzz.FrameFuzzer(9).frames(500)]
    assert a == b
    assert a != c


def test_datagrams_hold_the_frames_asked_for() -> None:
    fuzzer = fuzz.FrameFuzzer(10)
    counts = [n for n, _ in fuzzer.datagrams(1000)]
    assert sum(counts) == 1000 == sum(fuzzer.made.values())
    assert max(counts) > 1
