"""Single-producer / single-consumer byte rings in one shared-memory buffer (no I/O, no asyncio).

The shared-memory lockstep transport (:mod:`mavlink_dialect.shm_link`) keeps two of them in
one segment, one per direction; what goes through is the MAVLink byte stream itself (the
parser frames it), so the frames are the ones a TCP link carries.

Layout of a segment (:func:`segment_size`): a header of :data:`HEADER_B` bytes (the magic,
the simulator's pid, the capacity), then, for each ring, a control block of three cache
lines (``head``; ``tail``; the ``reader_sleeping`` and ``writer_waiting`` flags), then the
two data areas of ``capacity`` bytes each (a power of two).  ``head`` and ``tail`` are
64-bit counts of bytes written and read since the ring was reset (they do not wrap in
practice: 2**64 bytes); the byte of count ``c`` lives at ``c % capacity``.

Memory ordering (CPython on x86-64; every counter an aligned 8-byte store, which is
atomic there): the writer copies the data first and publishes ``head`` after it; the reader
reads ``head``, then the data, and publishes ``tail`` after the copy.  x86-64 keeps stores in
order and loads in order, so that is enough for the data.  What it may reorder is a store
before a later load, which the sleep protocol depends on (the reader stores
``reader_sleeping`` then loads ``head``; the writer stores ``head`` then loads
``reader_sleeping``): :func:`full_fence` sits between the two on both sides.

Wake-up protocol (no lost wake-up): a reader about to block calls :meth:`ByteRing.prepare_sleep`
(flag set, fence, ring checked again: data there means do not sleep); a writer calls
:meth:`ByteRing.write`, whose result says whether the reader sleeps (fence, flag checked and
cleared): then it rings the reader's doorbell.  The flag is cleared by the writer that rings,
so every clear is followed by a doorbell.  The same pair of steps, the other way round,
tells a writer that found the ring full when there is room again (``writer_waiting``).
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable

from mavlink_dialect.spin_gate import CAUGHT, LOST, MISSED

MAGIC = b"BASHM\x00v1"
"""First 8 bytes of a segment made by ``sitl serve --shm`` (a file without them is not ours)."""
HEADER_B = 64
"""Bytes of the segment header: magic, simulator pid, capacity (then padding)."""
_LINE_B = 64  # a cache line: head, tail and the flags each on their own
CONTROL_B = 3 * _LINE_B
"""Bytes of one ring's control block."""
DEFAULT_CAPACITY_B = 1 << 18
"""Bytes of each ring (256 KiB): a lockstep period carries about 200; a stalled reader
leaves the writer's further frames in its own queue (:class:`~mavlink_dialect.shm_link.ShmLink`)."""

_HEAD, _TAIL, _SLEEPING, _WAITING = 0, _LINE_B // 8, 2 * _LINE_B // 8, 2 * _LINE_B // 8 + 1
_FENCE = threading.Lock()


def full_fence() -> None:
    """A full memory barrier: an uncontended lock taken and given back.

    CPython's lock is a POSIX semaphore; taking it without waiting is an atomic
    compare-and-swap (``lock cmpxchg`` on x86-64), which no load or store crosses.
    About 0.1 us.
    """
    _FENCE.acquire()
    _FENCE.release()


def segment_size(capacity_b: int = DEFAULT_CAPACITY_B) -> int:
    """Bytes of a segment with two rings of ``capacity_b`` each."""
    return HEADER_B + 2 * CONTROL_B + 2 * capacity_b


def write_header(buf: memoryview, pid: int, capacity_b: int) -> None:
    """Stamp a new segment: zeroed rings, then the magic last (an attacher checks it)."""
    check_capacity(capacity_b)
    buf[:segment_size(capacity_b) - 2 * capacity_b] = bytes(HEADER_B + 2 * CONTROL_B)
    struct.pack_into("<QQ", buf, 8, pid, capacity_b)
    buf[:8] = MAGIC


def read_header(buf: memoryview) -> tuple[int, int]:
    """``(pid, capacity_b)`` of a segment; ValueError when it is not one of ours."""
    if len(buf) < HEADER_B or bytes(buf[:8]) != MAGIC:
        raise ValueError("not a segment of sitl serve --shm (bad magic)")
    pid, capacity_b = struct.unpack_from("<QQ", buf, 8)
    check_capacity(capacity_b)
    if len(buf) < segment_size(capacity_b):
        raise ValueError(f"segment too short for rings of {capacity_b} bytes")
    return pid, capacity_b


def check_capacity(capacity_b: int) -> None:
    """A ring's capacity must be a power of two, at least 4 KiB."""
    if capacity_b < 4096 or capacity_b & (capacity_b - 1):
        raise ValueError(f"ring capacity must be a power of two >= 4096, got {capacity_b}")


class ByteRing:
    """One direction: a writer's or a reader's view of ring ``index`` of a segment.

    Each side keeps its own counter locally (the writer ``head``, the reader ``tail``) and
    reads only the other's from the shared control block.  Make a new view after
    :meth:`reset`.
    """

    def __init__(self, buf: memoryview, index: int, capacity_b: int) -> None:
        check_capacity(capacity_b)
        control = HEADER_B + index * CONTROL_B
        self._ctl = buf[control:control + CONTROL_B].cast("Q")
        data = HEADER_B + 2 * CONTROL_B + index * capacity_b
        self._data = buf[data:data + capacity_b]
        self.capacity_b = capacity_b
        self._mask = capacity_b - 1
        self._head = self._ctl[_HEAD]
        self._tail = self._ctl[_TAIL]

    def reset(self) -> None:
        """Empty the ring and clear both flags (only while neither side uses it)."""
        ctl = self._ctl
        ctl[_HEAD] = ctl[_TAIL] = ctl[_SLEEPING] = ctl[_WAITING] = 0
        self._head = self._tail = 0

    def release(self) -> None:
        """Drop the views of the buffer (so that its mmap can be closed)."""
        self._ctl.release()
        self._data.release()

    # ------------------------------------------------------------------ writer side
    def free_b(self) -> int:
        """Bytes the writer may write now."""
        return self.capacity_b - (self._head - self._ctl[_TAIL])

    def write(self, data: bytes) -> bool:
        """Append ``data`` whole and publish it; True when the reader must be woken.

        ValueError when ``data`` does not fit (check :meth:`free_b`, or use
        :meth:`try_write`).
        """
        n = len(data)
        head = self._head
        if n > self.capacity_b - (head - self._ctl[_TAIL]):
            raise ValueError(f"{n} bytes do not fit in the ring")
        pos = head & self._mask
        first = min(n, self.capacity_b - pos)
        self._data[pos:pos + first] = data[:first]
        if first < n:  # wrap around
            self._data[:n - first] = data[first:]
        self._head = head + n
        full_fence()  # the data before the head that publishes it (x86-64 keeps store
        # order by itself; a weaker memory model, aarch64, does not)
        self._ctl[_HEAD] = head + n
        full_fence()
        if self._ctl[_SLEEPING]:
            self._ctl[_SLEEPING] = 0
            return True
        return False

    def try_write(self, data: bytes) -> bool | None:
        """:meth:`write` when it fits (its result); None when the ring is full.

        Full: ``writer_waiting`` is set, and the reader's :meth:`read` says to wake this
        writer once it made room.
        """
        if len(data) <= self.free_b():
            return self.write(data)
        self._ctl[_WAITING] = 1
        full_fence()
        if len(data) <= self.free_b():  # room made meanwhile: the reader may not know
            self._ctl[_WAITING] = 0
            return self.write(data)
        return None

    # ------------------------------------------------------------------ reader side
    def readable_b(self) -> int:
        """Bytes waiting to be read."""
        return self._ctl[_HEAD] - self._tail

    def read(self) -> tuple[bytes, bool]:
        """Everything waiting, and True when a writer waits for the room just made."""
        head = self._ctl[_HEAD]
        tail = self._tail
        n = head - tail
        if n == 0:
            return b"", False
        pos = tail & self._mask
        first = min(n, self.capacity_b - pos)
        if first == n:
            out = bytes(self._data[pos:pos + n])
        else:  # wrap around
            out = bytes(self._data[pos:]) + bytes(self._data[:n - first])
        self._tail = head
        full_fence()  # the copy's loads before the tail that frees the room
        self._ctl[_TAIL] = head
        full_fence()
        if self._ctl[_WAITING]:  # rare: a full ring
            self._ctl[_WAITING] = 0
            return out, True
        return out, False

    def wait_readable(self, spin_s: float, clock: Callable[[], float] = time.perf_counter,
                      pause: Callable[[], object] | None = None,
                      lost_s: float = math.inf) -> str:
        """Spin up to ``spin_s`` (``clock`` seconds) for data; the outcome for a SpinGate.

        ``CAUGHT`` when data came, ``MISSED`` when the time was up, ``LOST`` when a look
        came more than ``lost_s`` after the previous one: the core went to another process
        for a time slice (a busy machine), and a blocking wait, which the scheduler wakes
        first, is faster (data may have come meanwhile: :meth:`readable_b` says).
        ``pause`` is called between two looks (``os.sched_yield``: the core goes to the
        writer when both share it).
        """
        ctl, tail = self._ctl, self._tail
        if ctl[_HEAD] != tail:
            return CAUGHT
        now = clock()
        deadline = now + spin_s
        while now < deadline:
            if ctl[_HEAD] != tail:
                return CAUGHT
            if pause is not None:
                pause()
            last, now = now, clock()
            if now - last > lost_s:
                return LOST
        return CAUGHT if ctl[_HEAD] != tail else MISSED

    def prepare_sleep(self) -> bool:
        """Set ``reader_sleeping``; True when the ring is still empty: sleep.

        False when data came meanwhile (the flag is cleared again: read it).
        """
        ctl = self._ctl
        ctl[_SLEEPING] = 1
        full_fence()
        if ctl[_HEAD] != self._tail:
            ctl[_SLEEPING] = 0
            return False
        return True

    def woken(self) -> None:
        """The reader is awake (a doorbell or a timer): writers need not ring."""
        self._ctl[_SLEEPING] = 0
