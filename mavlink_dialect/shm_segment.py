"""The segment of shared-memory lockstep: ``/dev/shm/NAME`` and its control socket's address.

:class:`ShmSegment` maps the file holding the two rings of :mod:`mavlink_dialect.shm_ring`
(the simulator makes it and removes it at its exit; the autopilot attaches it).  Beside it,
the abstract Unix socket ``@ba-shm:NAME`` (:func:`control_address`): bound by the simulator,
so a bound address means a live simulator, and a segment file without one was left by a
simulator that was killed (:meth:`ShmSegment.create` replaces it, saying so).  The link
over both is :mod:`mavlink_dialect.shm_link`.
"""

from __future__ import annotations

import errno
import mmap
import os
import re
import socket
from collections.abc import Callable

from mavlink_dialect.shm_ring import (
    DEFAULT_CAPACITY_B,
    HEADER_B,
    MAGIC,
    ByteRing,
    read_header,
    segment_size,
    write_header,
)

SHM_DIR = "/dev/shm"
"""Where the segments live (POSIX shared memory on Linux)."""
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,62}")

class ShmError(OSError):
    """A segment that cannot be made or used (one line, for the CLI)."""


def shm_name(text: str) -> str:
    """A valid segment NAME (ValueError, one line, otherwise)."""
    if not _NAME.fullmatch(text):
        raise ValueError(f"bad shared-memory name {text!r}: 1 to 63 letters, digits, '_', '.' "
                         "or '-', starting with a letter or digit")
    return text


def control_address(name: str) -> str:
    """The abstract Unix socket of segment ``name`` (Linux: no file, gone with its owner)."""
    return f"\0ba-shm:{name}"


def segment_path(name: str) -> str:
    """The file of segment ``name``."""
    return os.path.join(SHM_DIR, name)


class ShmSegment:
    """The mapped file of one segment: made by the simulator, attached by the autopilot."""

    def __init__(self, name: str, fd: int, size: int, owner: bool) -> None:
        self.name = name
        self.owner = owner
        try:
            self._map = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self.buf = memoryview(self._map)
        self.pid, self.capacity_b = read_header(self.buf) if not owner else (os.getpid(), 0)

    @classmethod
    def create(cls, name: str, capacity_b: int = DEFAULT_CAPACITY_B,
               on_stale: Callable[[str], None] | None = None) -> ShmSegment:
        """A new segment ``name``.

        One of ours left behind (its simulator is gone: the caller holds
        :func:`control_address`) is replaced, said by ``on_stale(text)``.
        """
        path = segment_path(name)
        size = segment_size(capacity_b)
        flags = os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(path, flags, 0o600)
        except FileExistsError:
            pid = _stale_pid(path)
            if on_stale is not None:
                on_stale(f"shm:{name}: taking over the segment left by a simulator that is "
                         f"gone (pid {pid})")
            os.unlink(path)
            fd = os.open(path, flags, 0o600)
        except FileNotFoundError:
            raise ShmError(f"shm:{name}: no {SHM_DIR} on this system") from None
        try:
            os.ftruncate(fd, size)
            # the pages reserved now: a full tmpfs (Docker's /dev/shm is 64 MiB) is an error
            # here, not a SIGBUS at a ring write later
            os.posix_fallocate(fd, 0, size)
        except OSError:
            os.close(fd)
            os.unlink(path)
            raise
        seg = cls(name, fd, size, owner=True)
        write_header(seg.buf, os.getpid(), capacity_b)
        seg.capacity_b = capacity_b
        return seg

    @classmethod
    def attach(cls, name: str) -> ShmSegment:
        """Map the simulator's segment ``name`` (ShmError when missing or not ours)."""
        path = segment_path(name)
        try:
            fd = os.open(path, os.O_RDWR | getattr(os, "O_CLOEXEC", 0))
        except OSError as exc:
            raise ShmError(f"shm:{name}: cannot open {path}: {exc.strerror}") from None
        try:
            size = os.fstat(fd).st_size
            return cls(name, fd, size, owner=False)
        except (ValueError, OSError) as exc:
            raise ShmError(f"shm:{name}: {exc}") from None

    def rings(self, role: str) -> tuple[ByteRing, ByteRing]:
        """``(send, receive)`` rings of ``role`` ("sim": ring 0 out; "autopilot": ring 1 out)."""
        out = 0 if role == "sim" else 1
        return (ByteRing(self.buf, out, self.capacity_b),
                ByteRing(self.buf, 1 - out, self.capacity_b))

    def reset(self) -> None:
        """Empty both rings (the simulator, before it serves a new connection)."""
        for index in (0, 1):
            ring = ByteRing(self.buf, index, self.capacity_b)
            ring.reset()
            ring.release()

    def close(self) -> None:
        """Unmap (views still held elsewhere keep the mapping until they go)."""
        self.buf.release()
        try:
            self._map.close()
        except BufferError:  # a ring view not yet released: unmapped with it
            pass

    def unlink(self) -> None:
        """Remove the file (the simulator, at its exit); a missing file is fine."""
        try:
            os.unlink(segment_path(self.name))
        except FileNotFoundError:
            pass


def _stale_pid(path: str) -> int:
    """The pid in a left-behind segment (ShmError when the file is not one of ours)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(HEADER_B)
        if not head.strip(b"\0"):  # empty or zeros: a simulator killed before its header
            return 0
        if head[:8] != MAGIC or len(head) < HEADER_B:
            raise ValueError("not ours")
        return int.from_bytes(head[8:16], "little")
    except ValueError:
        raise ShmError(f"{path} exists and is not a segment of sitl serve --shm: remove it "
                       "or pick another name") from None
    except OSError as exc:
        raise ShmError(f"{path}: {exc.strerror}") from None


def listen_socket(name: str) -> socket.socket:
    """Bind and listen on :func:`control_address` (ShmError when a simulator has ``name``)."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(control_address(name))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise ShmError(f"shm:{name} is in use by another simulator") from None
        raise
    sock.listen(8)
    sock.setblocking(False)
    return sock


def connect_socket(name: str) -> socket.socket:
    """A socket connected to the simulator of ``name`` (ConnectionRefusedError: none yet)."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.setblocking(False)  # a full backlog is EAGAIN (retried), never a wait in the kernel
    try:
        sock.connect(control_address(name))
    except OSError:
        sock.close()
        raise
    return sock
