"""The shared-memory byte rings (mavlink_dialect.shm_ring): order, wrap-around, a full ring,
the sleep/doorbell protocol, a writer and a reader in two threads; and the gate that stops
the link's spin where it does not pay (mavlink_dialect.shm_link)."""

from __future__ import annotations

import random
import threading

import pytest

from mavlink_dialect import spin_gate
from mavlink_dialect.shm_ring import (
    MAGIC,
    ByteRing,
    read_header,
    segment_size,
    write_header,
)
from mavlink_dialect.spin_gate import CAUGHT, LOST, MISSED, SpinGate

CAP = 4096


def segment(capacity_b: int = CAP) -> memoryview:
    buf = memoryview(bytearray(segment_size(capacity_b)))
    write_header(buf, 1234, capacity_b)
    return buf


def pair(buf: memoryview, index: int = 0, capacity_b: int = CAP) -> tuple[ByteRing, ByteRing]:
    """A writer's and a reader's view of one ring (as the two processes have them)."""
    return ByteRing(buf, index, capacity_b), ByteRing(buf, index, capacity_b)


def test_header_round_trip_and_foreign_bytes_rejected() -> None:
    buf = segment()
    assert bytes(buf[:8]) == MAGIC
    assert read_header(buf) == (1234, CAP)
    with pytest.raises(ValueError, match="bad magic"):
        read_header(memoryview(bytearray(segment_size(CAP))))
    with pytest.raises(ValueError, match="power of two"):
        write_header(memoryview(bytearray(segment_size(CAP))), 1, 5000)


def test_bytes_come_out_in_order_across_the_wrap() -> None:
    tx, rx = pair(segment())
    rng = random.Random(7)
    sent, got = bytearray(), bytearray()
    for _ in range(200):  # 200 writes of up to 1500 bytes: the ring wraps ~40 times
        chunk = rng.randbytes(rng.randint(1, 1500))
        if len(chunk) > tx.free_b():
            data, _ = rx.read()
            got += data
        tx.write(chunk)
        sent += chunk
    data, _ = rx.read()
    got += data
    assert got == sent
    assert rx.read() == (b"", False)


def test_the_two_directions_are_separate() -> None:
    buf = segment()
    a_tx, a_rx = pair(buf, 0)
    b_tx, b_rx = pair(buf, 1)
    a_tx.write(b"to the autopilot")
    b_tx.write(b"to the simulator")
    assert a_rx.read()[0] == b"to the autopilot"
    assert b_rx.read()[0] == b"to the simulator"


def test_a_full_ring_refuses_whole_and_says_when_room_is_made() -> None:
    tx, rx = pair(segment())
    tx.write(bytes(CAP - 10))
    with pytest.raises(ValueError, match="do not fit"):
        tx.write(bytes(11))
    assert tx.try_write(bytes(11)) is None  # nothing written: the writer waits for room
    assert rx.readable_b() == CAP - 10
    data, room = rx.read()
    assert len(data) == CAP - 10 and room  # the reader is told to wake the writer
    assert tx.try_write(b"x" * 11) is False  # fits now, and the reader does not sleep
    assert rx.read() == (b"x" * 11, False)  # the flag was cleared: told once


def test_sleep_protocol_wakes_once_and_never_misses_data() -> None:
    tx, rx = pair(segment())
    assert rx.prepare_sleep()  # empty: may sleep
    assert tx.write(b"a") is True  # the reader sleeps: ring its doorbell
    assert tx.write(b"b") is False  # the flag was cleared by that ring: no second one
    assert not rx.prepare_sleep()  # data waiting: do not sleep (and the flag is down)
    assert tx.write(b"c") is False
    assert rx.read()[0] == b"abc"
    assert rx.prepare_sleep()
    rx.woken()  # woken by something else: writers need not ring
    assert tx.write(b"d") is False


def test_spin_sees_data_and_gives_up_at_its_deadline() -> None:
    tx, rx = pair(segment())
    now = [0.0]

    def clock() -> float:
        now[0] += 1e-6
        return now[0]

    looks: list[int] = []
    assert rx.wait_readable(50e-6, clock=clock, pause=lambda: looks.append(1)) == MISSED
    assert 45 <= len(looks) <= 51  # 1 us a look: it stopped at the deadline of the clock
    tx.write(b"z")
    assert rx.wait_readable(50e-6, clock=clock) == CAUGHT


def test_writer_and_reader_threads_lose_no_byte_and_no_wake_up() -> None:
    """A writer thread sends 20,000 numbered records of random sizes through a 4 KiB ring;
    the reader sleeps on an Event (the doorbell) whenever the ring is empty, and the
    writer on another when the ring is full.  A lost wake-up would stall one side: each
    wait is bounded, and a stall fails the test."""
    tx, rx = pair(segment())
    reader_bell, writer_bell = threading.Event(), threading.Event()
    count = 20_000
    rng = random.Random(3)
    records = [i.to_bytes(4, "little") + bytes([i % 251]) * rng.randint(0, 60)
               for i in range(count)]
    stalls: list[str] = []

    def writer() -> None:
        for rec in records:
            while True:
                wake = tx.try_write(rec)
                if wake is not None:
                    break
                if not writer_bell.wait(5.0):
                    stalls.append("writer never woken")
                    return
                writer_bell.clear()
            if wake:
                reader_bell.set()

    thread = threading.Thread(target=writer)
    thread.start()
    got = bytearray()
    total = sum(map(len, records))
    while len(got) < total and not stalls:
        data, room = rx.read()
        if room:
            writer_bell.set()
        if data:
            got += data
            continue
        if rx.prepare_sleep():
            if not reader_bell.wait(5.0):
                stalls.append("reader never woken")
                break
            reader_bell.clear()
            rx.woken()
    thread.join(10.0)
    assert not stalls, stalls
    assert bytes(got) == b"".join(records)


def test_spin_gate_closes_after_misses_in_a_row_and_tries_again() -> None:
    gate = SpinGate()
    assert gate.open
    gate.spun(MISSED)
    gate.spun(MISSED)
    gate.spun(CAUGHT)  # caught: the misses start again from 0
    gate.spun(MISSED)
    gate.spun(MISSED)
    assert gate.open
    gate.spun(MISSED)  # 3 in a row: the next SKIPS answers are not spun for
    assert not gate.open
    for _ in range(spin_gate.SKIPS - 1):
        gate.skip()
        assert not gate.open
    gate.skip()
    assert gate.open  # then it tries again
    assert (gate.caught, gate.missed, gate.skipped) == (1, 5, spin_gate.SKIPS)


def closed_for(gate: SpinGate) -> int:
    """Answers the closed gate lets go without a spin before it opens again."""
    n = 0
    while not gate.open:
        gate.skip()
        n += 1
    return n


def test_lost_cores_close_the_gate_as_misses_and_the_back_off_doubles() -> None:
    """On a busy machine the spin dies out: each closing without a caught answer between
    doubles the answers not spun for, up to MAX_SKIPS; a caught answer starts again."""
    gate = SpinGate()
    closes = []
    for _ in range(10):
        gate.spun(LOST)
        gate.spun(MISSED)
        assert gate.open  # two in a row: not yet
        gate.spun(LOST)
        closes.append(closed_for(gate))
    assert closes[:4] == [64, 128, 256, 512]
    assert closes[-1] == spin_gate.MAX_SKIPS == max(closes)
    assert (gate.lost, gate.missed) == (20, 10)
    gate.spun(CAUGHT)
    for _ in range(spin_gate.MISSES):
        gate.spun(LOST)
    assert closed_for(gate) == spin_gate.SKIPS


def test_spin_ends_when_a_yield_lost_the_core() -> None:
    _, rx = pair(segment())
    now = [0.0]

    def clock() -> float:
        return now[0]

    def slice_lost() -> None:  # the yield gave the core away for a 3 ms time slice
        now[0] += 3e-3

    looks: list[int] = []

    def counted() -> None:
        looks.append(1)
        slice_lost()

    assert rx.wait_readable(1.0, clock=clock, pause=counted, lost_s=200e-6) == LOST
    assert len(looks) == 1  # not 333 more time slices: the blocking wait takes over


@pytest.mark.parametrize("content", [b"", bytes(64)], ids=["empty", "zeros"])
def test_a_segment_file_without_its_header_is_taken_over(content: bytes) -> None:
    """A simulator killed between creating the file and writing its header left it: ours."""
    import os

    from mavlink_dialect.shm_segment import ShmSegment, segment_path

    name = f"ba-test-headerless-{os.getpid()}"
    with open(segment_path(name), "wb") as fh:
        fh.write(content)
    said: list[str] = []
    try:
        seg = ShmSegment.create(name, capacity_b=4096, on_stale=said.append)
        assert said and "taking over the segment" in said[0]
        assert seg.owner and seg.pid == os.getpid()
        seg.close()
    finally:
        if os.path.exists(segment_path(name)):
            os.unlink(segment_path(name))
