"""The flight log fails alone (issue 10, defect 1): writes never raise nor wait for the disk.

:class:`mavlink_dialect.tlog.SpooledTlogWriter` against real failing files (``/dev/full``
gives ENOSPC on every write), a file object whose writes raise EIO, and a file whose
writes block (a slow disk); :class:`autopilot.flight_log.FlightLog`.  The autopilot on a
full tmpfs is in ``tests/integration/test_isolation.py``.
"""

from __future__ import annotations

import errno
import io
import os
import threading
import time
from pathlib import Path

import pytest
from tlog_frames import sample_frames

from autopilot.flight_log import FlightLog
from autopilot.state import VehicleState
from autopilot.target import AttitudeTarget
from mavlink_dialect import mavlink
from mavlink_dialect.tlog import SpooledTlogWriter, read_tlog

FLUSH_S = 0.01


class Events:
    """What a writer reported, and a way to wait for it (set from the writer thread)."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bool]] = []
        self.seen = threading.Event()

    def __call__(self, text: str, stopped: bool) -> None:
        self.items.append((text, stopped))
        self.seen.set()


class FailingFile(io.RawIOBase):
    """A file whose writes fail with ``errno`` after ``good`` bytes (a disk that dies)."""

    def __init__(self, err: int, good: int = 0) -> None:
        self.err, self.left, self.data = err, good, bytearray()

    def writable(self) -> bool:
        return True

    def write(self, b: bytes) -> int:  # type: ignore[override]
        if self.left <= 0:
            raise OSError(self.err, os.strerror(self.err))
        n = min(len(b), self.left)
        self.data += bytes(b[:n])
        self.left -= n
        return n


class SlowFile(io.RawIOBase):
    """A file whose writes wait until ``release`` is set (a disk that stalls)."""

    def __init__(self) -> None:
        self.release, self.entered, self.data = threading.Event(), threading.Event(), bytearray()

    def writable(self) -> bool:
        return True

    def write(self, b: bytes) -> int:  # type: ignore[override]
        self.entered.set()
        self.release.wait(30.0)
        self.data += bytes(b)
        return len(b)


def test_spool_round_trip(tmp_path: Path) -> None:
    frames = sample_frames()
    path = tmp_path / "a" / "f.tlog"
    w = SpooledTlogWriter(path, flush_interval_s=FLUSH_S)
    for k, f in enumerate(frames):
        w.write(1000 + k, f)
    w.write(5, frames[0] + frames[1])  # not one frame: dropped, counted, no exception
    w.close()
    w.close()
    assert w.closed and w.error is None and w.invalid == 1 and w.dropped == 0
    records = list(read_tlog(path))
    assert [r.raw for r in records] == frames
    assert [r.t_us for r in records] == [1000 + k for k in range(len(frames))]
    w.write(9, frames[0])  # after close: dropped, never raises
    assert w.dropped == 1


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full on this system")
def test_spool_on_a_full_disk_stops_once_and_never_raises() -> None:
    events = Events()
    w = SpooledTlogWriter("/dev/full", flush_interval_s=FLUSH_S, on_event=events)
    frame = sample_frames(2)[1]
    try:
        w.write(1, frame)
        assert events.seen.wait(10.0), "the failed write was not reported"
        for k in range(1000):  # after the failure: all dropped, none raises
            w.write(k, frame)
    finally:
        w.close()
    assert isinstance(w.error, OSError) and w.error.errno == errno.ENOSPC
    assert w.failed and w.dropped >= 1000
    assert events.items == [("log: write failed (No space left on device): logging stopped",
                             True)]


def test_spool_on_eio_after_some_bytes() -> None:
    events = Events()
    file = FailingFile(errno.EIO, good=100)
    w = SpooledTlogWriter("eio.tlog", flush_interval_s=FLUSH_S, on_event=events, file=file)
    frames = sample_frames(20)
    try:
        for k, f in enumerate(frames):
            w.write(k, f)
        assert events.seen.wait(10.0)
        w.write(99, frames[0])
    finally:
        w.close()
    assert w.error is not None and w.error.errno == errno.EIO
    assert len(file.data) == 100  # what the disk took before it failed
    assert events.items == [("log: write failed (Input/output error): logging stopped", True)]


def test_spool_full_queue_drops_and_counts_never_blocks() -> None:
    events = Events()
    file = SlowFile()
    frame = sample_frames(2)[1]
    record = 8 + len(frame)
    w = SpooledTlogWriter("slow.tlog", flush_interval_s=FLUSH_S, on_event=events,
                          capacity_bytes=10 * record, file=file)
    try:
        w.write(0, frame)
        assert file.entered.wait(10.0)  # the writer thread is stuck in the disk
        for k in range(1, 100):  # room for 10 records (the one being written counts)
            w.write(k, frame)  # the rest dropped, none waits
        assert w.records == 10 and w.dropped == 90
        file.release.set()
        assert events.seen.wait(10.0)
    finally:
        file.release.set()
        w.close()
    assert w.error is None
    assert len(events.items) == 1 and events.items[0][1] is False, events.items
    assert "records dropped" in events.items[0][0]
    assert len(file.data) == 10 * record


def test_flight_log_on_a_folder_that_cannot_be_made_is_a_start_up_error(tmp_path: Path) -> None:
    """A ``--log-dir`` that cannot be written is bad input: the process exits with the error
    (an OSError out of open), unlike a disk that fails later, which only stops the log."""
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    state = VehicleState(target=AttitudeTarget())
    said: list[tuple[int, str]] = []
    flight_log = FlightLog(1, 1, state)
    with pytest.raises(OSError):
        flight_log.open(blocker / "logs", 0, report=lambda s, t: said.append((s, t)))
    assert not flight_log.active and state.logging is None and said == []
    flight_log.write(1, sample_frames(1)[0])  # never raises
    flight_log.write_message(1, mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
    flight_log.close()


async def test_flight_log_writes_and_shows_its_health(tmp_path: Path) -> None:
    state = VehicleState(target=AttitudeTarget())
    said: list[tuple[int, str]] = []
    flight_log = FlightLog(1, 1, state)
    assert state.logging is None  # no log: SYS_STATUS has no logging bit
    wall0_us = time.time_ns() // 1000
    path = flight_log.open(tmp_path, 0, [mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)],
                           report=lambda s, t: said.append((s, t)))
    t0 = flight_log.offset_us  # Unix time of autopilot time 0 (issue 12: one time base)
    assert wall0_us <= t0 <= time.time_ns() // 1000
    assert path.exists() and flight_log.active and state.logging is True
    flight_log.write(7, sample_frames(2)[1])
    flight_log.close()
    assert [(r.t_us, r.msg.get_type()) for r in read_tlog(path)] == [
        (t0, "HEARTBEAT"), (t0 + 7, "ATTITUDE_QUATERNION")]
    assert said == []
