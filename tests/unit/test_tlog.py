"""Tests of mavlink_dialect.tlog: round trip, damage, flush policy, cost (in process).

Reading by mavutil and SIGKILL are in ``tests/integration/test_tlog_processes.py``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from tlog_frames import sample_frames, write_log

from mavlink_dialect.tlog import (
    TlogError,
    TlogWriter,
    frame_length,
    read_tlog,
    split_frames,
)


def test_frame_length_v1_v2_signed() -> None:
    frames = sample_frames(4)
    for f in frames:
        assert frame_length(f) == len(f)
    signed = bytearray(frames[0])
    signed[2] |= 1
    assert frame_length(bytes(signed)) == len(frames[0]) + 13
    assert frame_length(b"\x00\x01\x02") is None
    assert frame_length(b"\xfd") is None


def test_round_trip(tmp_path: Path) -> None:
    frames = sample_frames()
    path = tmp_path / "a" / "b" / "flight.tlog"  # parents created
    stamps = write_log(path, frames)
    assert path.stat().st_size == sum(8 + len(f) for f in frames)
    warnings: list[str] = []
    records = list(read_tlog(path, on_warning=warnings.append))
    assert warnings == []
    assert [r.t_us for r in records] == stamps
    assert [r.raw for r in records] == frames
    assert records[1].msg.get_type() == "ATTITUDE_QUATERNION"
    assert records[2].msg.get_type() == "BA_CONTROLLER_STATUS"
    assert records[2].msg.gamma_nm == pytest.approx([0.1, -0.2, 0.15])
    assert records[-1].msg.get_type() == "HEARTBEAT"
    assert records[0].msg._timestamp == pytest.approx(stamps[0] * 1e-6)


def test_write_refuses_not_one_frame(tmp_path: Path) -> None:
    frames = sample_frames(2)
    with TlogWriter(tmp_path / "x.tlog") as w, pytest.raises(ValueError):
        w.write(0, frames[0] + frames[1])
    with TlogWriter(tmp_path / "y.tlog") as w, pytest.raises(ValueError):
        w.write(0, frames[0][:-1])


def test_write_frames_splits_and_skips_garbage(tmp_path: Path) -> None:
    frames = sample_frames(6)
    data = b"\x00\x11" + frames[0] + frames[1] + b"zz" + b"".join(frames[2:]) + frames[0][:5]
    assert list(split_frames(data)) == frames
    path = tmp_path / "w.tlog"
    with TlogWriter(path) as w:
        assert w.write_frames(42, data) == len(frames)
    records = list(read_tlog(path))
    assert [r.raw for r in records] == frames
    assert {r.t_us for r in records} == {42}


def test_truncated_last_record(tmp_path: Path) -> None:
    frames = sample_frames(10)
    path = tmp_path / "t.tlog"
    write_log(path, frames)
    data = path.read_bytes()
    for cut in (3, 8 + 5, 8 + len(frames[-1]) - 1):
        path.write_bytes(data[:len(data) - cut])
        warnings: list[str] = []
        records = list(read_tlog(path, on_warning=warnings.append))
        assert [r.raw for r in records] == frames[:-1]
        assert len(warnings) == 1 and "truncated" in warnings[0]
        assert f"offset {len(data) - 8 - len(frames[-1])}" in warnings[0]


def test_garbage_in_the_middle(tmp_path: Path) -> None:
    frames = sample_frames(20)
    path = tmp_path / "g.tlog"
    write_log(path, frames)
    data = path.read_bytes()
    offset = sum(8 + len(f) for f in frames[:7])
    # garbage with frame magics in it, inserted between two records
    garbage = b"\xfd\x09\x00garbage\xfe\x03junk" * 3
    path.write_bytes(data[:offset] + garbage + data[offset:])
    warnings: list[str] = []
    records = list(read_tlog(path, on_warning=warnings.append))
    assert [r.raw for r in records] == frames
    assert len(warnings) == 1 and f"offset {offset}" in warnings[0]
    assert f"resynchronised at offset {offset + len(garbage)}" in warnings[0]


def test_overwritten_bytes_and_bad_crc(tmp_path: Path) -> None:
    frames = sample_frames(20)
    path = tmp_path / "c.tlog"
    write_log(path, frames)
    data = bytearray(path.read_bytes())
    start5 = sum(8 + len(f) for f in frames[:5])
    data[start5 + 8 + 12] ^= 0xFF  # a payload byte of record 5: its CRC fails
    start12 = sum(8 + len(f) for f in frames[:12])
    data[start12 + 3:start12 + 20] = b"\xff" * 17  # record 12 smashed
    path.write_bytes(bytes(data))
    warnings: list[str] = []
    records = list(read_tlog(path, on_warning=warnings.append))
    expected = [f for k, f in enumerate(frames) if k not in (5, 12)]
    assert [r.raw for r in records] == expected
    assert len(warnings) == 2
    assert f"offset {start5}" in warnings[0] and "CRC" in warnings[0]
    assert f"offset {start12}" in warnings[1]


def test_missing_file_raises_clear_error(tmp_path: Path) -> None:
    with pytest.raises(TlogError, match="cannot read"):
        list(read_tlog(tmp_path / "nope.tlog"))


def test_empty_and_pure_garbage(tmp_path: Path) -> None:
    path = tmp_path / "e.tlog"
    path.write_bytes(b"")
    assert list(read_tlog(path)) == []
    path.write_bytes(os.urandom(5000).replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00"))
    warnings: list[str] = []
    assert list(read_tlog(path, on_warning=warnings.append)) == []
    assert len(warnings) == 1 and "offset 0" in warnings[0]


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_flush_policy(tmp_path: Path) -> None:
    frames = sample_frames(4)
    clock = FakeClock()
    path = tmp_path / "f.tlog"
    w = TlogWriter(path, flush_interval_s=0.1, clock=clock)
    w.write(1, frames[0])
    clock.t += 0.05
    w.write(2, frames[1])
    assert path.stat().st_size == 0  # still in the process's buffer
    clock.t += 0.06  # 0.11 s since the last flush: flushed on this write
    w.write(3, frames[2])
    size3 = sum(8 + len(f) for f in frames[:3])
    assert path.stat().st_size == size3
    clock.t += 0.05
    w.write(4, frames[3])
    assert path.stat().st_size == size3
    w.flush()
    assert path.stat().st_size == size3 + 8 + len(frames[3])
    w.close()
    w.close()
    assert w.closed
    with pytest.raises(ValueError):
        w.write(5, frames[0])


def test_write_cost(tmp_path: Path) -> None:
    """write() must be cheap: report it (a few hundred ns on a laptop).

    Measured in this process's CPU time, which other processes on a busy machine do not
    lengthen (wall time would).
    """
    frame = sample_frames(2)[1]
    n = 100_000
    with TlogWriter(tmp_path / "cost.tlog") as w:
        t0 = time.process_time()
        for k in range(n):
            w.write(k, frame)
        cost = (time.process_time() - t0) / n
    print(f"TlogWriter.write: {cost * 1e9:.0f} ns per record")
    assert cost < 20e-6


def test_types_filter_still_checks_skipped_records(tmp_path: Path) -> None:
    frames = sample_frames(24)
    path = tmp_path / "types.tlog"
    write_log(path, frames)
    full = list(read_tlog(path))
    wanted = {"BA_CONTROLLER_STATUS", "HEARTBEAT"}
    some = list(read_tlog(path, types=wanted))
    assert some == [r for r in full if r.msg.get_type() in wanted]
    assert len(some) == 13  # 6 status, 6 heartbeats and the MAVLink 1 heartbeat
    data = bytearray(path.read_bytes())
    start = sum(8 + len(f) for f in frames[:3])  # a STATUSTEXT (not wanted): CRC broken
    data[start + 8 + 11] ^= 0x55
    path.write_bytes(bytes(data))
    warnings: list[str] = []
    again = list(read_tlog(path, types=wanted, on_warning=warnings.append))
    assert again == some
    assert len(warnings) == 1 and f"offset {start}" in warnings[0] and "CRC" in warnings[0]
