"""Telemetry logs (``.tlog``): write them cheaply, read them back robustly.

The format is QGroundControl's and MAVProxy's: a sequence of records, each an 8-byte
big-endian unsigned timestamp in microseconds followed by one raw MAVLink frame::

    record = uint64_be t_us | frame
    frame  = 0xFD len incompat compat seq sys comp msgid[3] payload[len] crc[2] [sig[13]]
             (MAVLink 2: 12 + len bytes, + 13 when incompat & 1 = signed)
           | 0xFE len seq sys comp msgid payload[len] crc[2]   (MAVLink 1: 8 + len bytes)

pymavlink's ``mavutil.mavlink_connection(path)`` and ``mavlogdump.py`` read these files.

:class:`TlogWriter` is meant for a hot loop: one buffered ``write`` per record, and
``file.flush()`` (one syscall) only when ``flush_interval_s`` has passed on its clock since
the last flush, so that a process killed with SIGKILL loses at most that much of its log.

:class:`SpooledTlogWriter` is for a loop that must never wait for the disk or fail with it (the
autopilot's flight log): ``write`` only appends to a bounded in-memory queue and never raises;
a thread of its own writes the queue to the file every ``flush_interval_s``.  A full queue
drops records (counted); the first failed write (a full disk, EIO) stops the logging, and
is reported once to ``on_event``.

:func:`read_tlog` reads a file, skipping damage (a truncated last record, garbage, a bad
CRC) with a one-line warning naming the byte offset, and resynchronises on the next
plausible record: a timestamp followed by a frame of a known message whose CRC checks.
"""

from __future__ import annotations

import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from types import TracebackType
from typing import IO, Any, NamedTuple

from mavlink_dialect import mavlink
from mavlink_dialect.frames import (
    IFLAG_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    MIN_FRAME_LEN,
    SIGNATURE_LEN,
    V1_OVERHEAD,
    V2_OVERHEAD,
    frame_length,
    split_frames,
)

TIMESTAMP_LEN = 8
DEFAULT_FLUSH_INTERVAL_S = 0.1
WRITE_BUFFER_BYTES = 1 << 16

_TIMESTAMP = struct.Struct(">Q")
_pack_timestamp = _TIMESTAMP.pack
WarningHandler = Callable[[str], None]


class TlogError(OSError):
    """A log file that cannot be opened or read (not damage inside it)."""


class TlogWriter:
    """Append records to a ``.tlog``, flushed to the OS every ``flush_interval_s``.

    Not thread-safe, no threads: call it from one thread (the event loop).  The parent
    directories are created.  ``clock`` (s, monotonic) is only used for the flush policy.
    """

    def __init__(self, path: str | Path, *, flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not flush_interval_s >= 0.0:
            raise ValueError(f"flush_interval_s must be >= 0, got {flush_interval_s!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] | None = open(self.path, "wb", buffering=WRITE_BUFFER_BYTES)  # noqa: SIM115
        self._write = self._file.write
        self._clock = clock
        self.flush_interval_s = float(flush_interval_s)
        self._next_flush = clock() + self.flush_interval_s
        self.records = 0

    def write(self, t_us: int, frame: bytes) -> None:
        """Append one record: ``t_us`` (us, 0..2**64-1) and exactly one MAVLink ``frame``."""
        # frame_length() inlined: this is called for every frame of the autopilot
        size = len(frame)
        if size < MIN_FRAME_LEN or size != (
                V2_OVERHEAD + frame[1] + (SIGNATURE_LEN if frame[2] & IFLAG_SIGNED else 0)
                if frame[0] == MAGIC_V2 else
                V1_OVERHEAD + frame[1] if frame[0] == MAGIC_V1 else -1):
            raise ValueError(f"not exactly one MAVLink frame ({size} bytes)")
        self._write(_pack_timestamp(t_us) + frame)
        self.records += 1
        if self._clock() >= self._next_flush:
            self.flush()

    def write_frames(self, t_us: int, data: bytes | bytearray) -> int:
        """Append one record per complete frame of ``data`` (see :func:`split_frames`).

        Returns the number of records written.
        """
        count = 0
        stamp = _TIMESTAMP.pack(t_us)
        write = self._write
        for frame in split_frames(data):
            write(stamp)
            write(frame)
            count += 1
        self.records += count
        if count and self._clock() >= self._next_flush:
            self.flush()
        return count

    def flush(self) -> None:
        """Hand the buffered records to the OS now."""
        if self._file is not None:
            self._file.flush()
        self._next_flush = self._clock() + self.flush_interval_s

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None
            self._write = _closed_write

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._file is None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _closed_write(data: bytes) -> int:
    raise ValueError("write to a closed TlogWriter")


SPOOL_CAPACITY_BYTES = 4 << 20
"""Bytes the spool may hold waiting for the disk (several seconds of a lockstep log)."""


_U64 = (1 << 64) - 1


class SpooledTlogWriter:
    """A ``.tlog`` written by a thread of its own; :meth:`write` never blocks nor raises.

    The caller's thread only appends records to a queue bounded by ``capacity_bytes``; the
    writer thread hands them to the OS every ``flush_interval_s`` (so a process killed with
    SIGKILL loses about that much).  Records that do not fit are dropped and counted in
    :attr:`dropped`, as are records that are not one MAVLink frame (:attr:`invalid`).  The
    first OSError of the file (ENOSPC, EIO, ...) stops the logging for good: :attr:`error`
    keeps it, and ``on_event(text, True)`` is called once with a one-line text, from the
    writer thread; ``on_event(text, False)`` once at the first record dropped for want of
    room (the logging goes on).
    ``file``: an open binary file to write to instead of opening ``path`` (mode ``wb``,
    parents created); opening it may raise OSError.
    """

    def __init__(self, path: str | Path, *, flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
                 capacity_bytes: int = SPOOL_CAPACITY_BYTES,
                 on_event: Callable[[str, bool], None] | None = None,
                 file: IO[bytes] | None = None) -> None:
        if not flush_interval_s > 0.0:
            raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s!r}")
        self.path = Path(path)
        if file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            file = open(self.path, "wb", buffering=0)  # noqa: SIM115
        self._file: IO[bytes] = file
        self.flush_interval_s = float(flush_interval_s)
        self.capacity_bytes = int(capacity_bytes)
        self._on_event = on_event if on_event is not None else (lambda text, stopped: None)
        self._queue: deque[bytes] = deque()
        self._in_bytes = 0  # written by the caller's thread only
        self._out_bytes = 0  # written by the writer thread only
        self.records = 0
        self.dropped = 0
        self.invalid = 0
        self.written_bytes = 0
        self.error: OSError | None = None
        self._stopped = False  # no more records accepted (failed or closed)
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"tlog {self.path.name}",
                                        daemon=True)
        self._thread.start()

    @property
    def failed(self) -> bool:
        """True once a write of the file failed (the logging has stopped)."""
        return self.error is not None

    def write(self, t_us: int, frame: bytes) -> None:
        """Queue one record: ``t_us`` (us, 0..2**64-1) and exactly one MAVLink ``frame``."""
        if self._stopped:
            self.dropped += 1
            return
        size = len(frame)  # _is_one_frame() inlined: this is called for every frame
        if size < MIN_FRAME_LEN or size != (
                V2_OVERHEAD + frame[1] + (SIGNATURE_LEN if frame[2] & IFLAG_SIGNED else 0)
                if frame[0] == MAGIC_V2 else
                V1_OVERHEAD + frame[1] if frame[0] == MAGIC_V1 else -1):
            self.invalid += 1
            return
        size += TIMESTAMP_LEN
        if self._in_bytes - self._out_bytes + size > self.capacity_bytes:
            self.dropped += 1
            return
        self._queue.append(_pack_timestamp(t_us & _U64) + frame)
        self._in_bytes += size
        self.records += 1

    def close(self, timeout_s: float = 2.0) -> None:
        """Write what is queued, stop the thread and close the file (idempotent).

        Waits at most ``timeout_s`` for the thread (a hung disk keeps it, a daemon).
        """
        self._stopped = True
        if not self._closing.is_set():
            self._closing.set()
            self._thread.join(timeout_s)

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._closing.is_set()

    def _run(self) -> None:
        reported_drops = False
        while True:
            closing = self._closing.wait(self.flush_interval_s)
            if self.error is None:
                self._drain()
            if not reported_drops and self.dropped and self.error is None:
                reported_drops = True
                self._event(f"log: writing too slow, records dropped ({self.dropped} so far)",
                            stopped=False)
            if closing:
                break
        try:
            self._file.close()
        except OSError as exc:
            if self.error is None:
                self._fail(exc)

    def _drain(self) -> None:
        queue = self._queue
        n = len(queue)
        if not n:
            return
        data = b"".join([queue.popleft() for _ in range(n)])
        try:
            view = memoryview(data)
            while view:
                k = self._file.write(view)
                if not k:  # a raw file that wrote nothing: no progress is possible
                    raise OSError(f"short write ({len(view)} bytes left)")
                view = view[k:]
            self._file.flush()
        except OSError as exc:
            self._fail(exc)
            return
        self.written_bytes += len(data)
        self._out_bytes += len(data)

    def _fail(self, exc: OSError) -> None:
        self.error = exc
        self._stopped = True
        self._queue.clear()
        self._event(f"log: write failed ({exc.strerror or exc}): logging stopped", stopped=True)

    def _event(self, text: str, *, stopped: bool) -> None:
        try:
            self._on_event(text, stopped)
        except Exception:  # a reporter failing must not kill the writer
            pass


class TlogRecord(NamedTuple):
    """One record of a log: its timestamp (us), the decoded message, the raw frame."""

    t_us: int
    msg: Any
    raw: bytes


def _decoder() -> Any:
    return mavlink.MAVLink(None, srcSystem=255, srcComponent=0)


def _decode(codec: Any, data: bytes, pos: int, *, verified: bool) -> tuple[Any, int] | str:
    """Decode the record at ``pos``: ``(msg, record length)`` or why it is no record.

    ``verified``: only accept a known message whose CRC checks (when resynchronising).
    """
    fpos = pos + TIMESTAMP_LEN
    n = frame_length(data, fpos)
    if n is None:
        if fpos >= len(data) or data[fpos] in (MAGIC_V1, MAGIC_V2):
            return "truncated record"
        return f"no frame magic (0x{data[fpos]:02x})"
    if fpos + n > len(data):
        return "truncated record"
    if data[fpos] == MAGIC_V2 and data[fpos + 2] & ~IFLAG_SIGNED:
        return f"bad incompat_flags 0x{data[fpos + 2]:02x}"
    try:
        msg = codec.decode(bytearray(data[fpos:fpos + n]))
    except Exception as exc:  # pymavlink raises MAVError and, on odd input, others
        return str(getattr(exc, "message", exc)).splitlines()[0]
    if verified and isinstance(msg, mavlink.MAVLink_unknown):
        return "unknown message id"
    return msg, TIMESTAMP_LEN + n


def _msg_id(data: bytes, fpos: int) -> int:
    if data[fpos] == MAGIC_V2:
        return data[fpos + 7] | data[fpos + 8] << 8 | data[fpos + 9] << 16
    return data[fpos + 5]


def _crc_ok(data: bytes, fpos: int, n: int, crc_extra: int) -> bool:
    """True when the frame's CRC (with ``crc_extra``) checks, without decoding it."""
    sig = SIGNATURE_LEN if data[fpos] == MAGIC_V2 and data[fpos + 2] & IFLAG_SIGNED else 0
    end = fpos + n - sig
    crc = mavlink.x25crc(data[fpos + 1:end - 2])
    crc.accumulate(bytes((crc_extra,)))
    return crc.crc == (data[end - 2] | data[end - 1] << 8)


def read_tlog(path: str | Path, *, on_warning: WarningHandler | None = None,
              types: Collection[str] | None = None) -> Iterator[TlogRecord]:
    """The records of a ``.tlog``, decoded with our dialect, damage skipped.

    Damage never raises: each damaged span is reported once to ``on_warning`` (one line
    with the byte offset) and reading resumes at the next plausible record.  A frame of a
    message id our dialect does not know is yielded (as pymavlink's ``UNKNOWN_<id>``)
    only where the record structure is intact before and after it.  ``msg._timestamp``
    is set to ``t_us / 1e6`` as mavutil does.  ``types``: only records of these message
    types are decoded and yielded (the others are still checked, by length and CRC, which
    is several times faster than decoding them).  Raises :class:`TlogError` when the file
    cannot be read.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise TlogError(f"cannot read {path}: {exc.strerror or exc}") from None
    warn = on_warning if on_warning is not None else (lambda text: None)
    codec = _decoder()
    skip: dict[int, int] = {}  # message id -> crc_extra of the types not wanted
    if types is not None:
        wanted = set(types)
        skip = {i: cls.crc_extra for i, cls in mavlink.mavlink_map.items()
                if cls.msgname not in wanted}
    pos, end = 0, len(data)
    while pos < end:
        if skip:
            fpos = pos + TIMESTAMP_LEN
            n = frame_length(data, fpos)
            if n is not None and fpos + n <= end:
                extra = skip.get(_msg_id(data, fpos))
                if extra is not None and (data[fpos] == MAGIC_V1 or not data[fpos + 2] & 0xFE) \
                        and _crc_ok(data, fpos, n, extra):
                    pos += TIMESTAMP_LEN + n
                    continue
        got = _decode(codec, data, pos, verified=False)
        if isinstance(got, tuple) and isinstance(got[0], mavlink.MAVLink_unknown):
            nxt = pos + got[1]
            if nxt < end and not isinstance(_decode(codec, data, nxt, verified=True), tuple):
                got = "unknown message id, next record implausible"
        if isinstance(got, tuple) and types is not None and got[0].get_type() not in types:
            pos += got[1]  # not wanted (an unknown id, or a frame the fast path passed on)
            continue
        if isinstance(got, tuple):
            msg, n = got
            t_us = _TIMESTAMP.unpack_from(data, pos)[0]
            msg._timestamp = t_us * 1e-6
            yield TlogRecord(t_us, msg, bytes(data[pos + TIMESTAMP_LEN:pos + n]))
            pos += n
            continue
        reason = got
        resume = _resync(codec, data, pos + 1)
        if resume is None:
            if reason == "truncated record" or end - pos < TIMESTAMP_LEN + MIN_FRAME_LEN:
                warn(f"offset {pos}: truncated record at the end of the file "
                     f"({end - pos} bytes), ignored")
            else:
                warn(f"offset {pos}: {reason}; no valid record after it "
                     f"({end - pos} bytes ignored)")
            return
        warn(f"offset {pos}: {reason}; skipped {resume - pos} bytes, "
             f"resynchronised at offset {resume}")
        pos = resume


def _resync(codec: Any, data: bytes, start: int) -> int | None:
    """Offset of the next plausible record at or after ``start``, None if there is none.

    Plausible: a frame magic 8 bytes after it, starting a known message whose CRC checks.
    """
    end = len(data)
    i = start + TIMESTAMP_LEN
    while i < end:
        j1 = data.find(b"\xfd", i)
        j2 = data.find(b"\xfe", i)
        candidates = [j for j in (j1, j2) if j >= 0]
        if not candidates:
            return None
        j = min(candidates)
        if isinstance(_decode(codec, data, j - TIMESTAMP_LEN, verified=True), tuple):
            return j - TIMESTAMP_LEN
        i = j + 1
    return None
