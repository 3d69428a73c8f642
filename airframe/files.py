"""Reading a small configuration file safely: regular files only, bounded size, no blocking.

Used for the vehicle TOML (:mod:`airframe.vehicle`) and the params file
(:mod:`autopilot.params_file`).  A FIFO, a device or a directory is refused from its
``stat`` without being opened (a FIFO would block ``open`` until a writer comes); the file
is opened with ``O_NONBLOCK`` besides, checked again on the open descriptor (it may have
been replaced), and read up to its limit.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

MAX_CONFIG_BYTES = 1 << 20
"""Largest configuration file read (1 MiB): ours are a few kB."""


class FileRefused(Exception):  # noqa: N818 - a refusal, not a programming error
    """A path that is not a small readable regular file; the message says why."""


def read_small_file(path: str | os.PathLike[str], max_bytes: int = MAX_CONFIG_BYTES) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them.

    Raises FileNotFoundError when it does not exist, :class:`FileRefused` otherwise.
    """
    target = Path(path)
    try:
        info = os.stat(target)
        if not stat.S_ISREG(info.st_mode):
            raise FileRefused("not a regular file")
        if info.st_size > max_bytes:
            raise FileRefused(f"{info.st_size} bytes, more than {max_bytes}")
        fd = os.open(target, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0))
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise FileRefused("not a regular file")
            data = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise FileRefused(reason) from exc
    if len(data) > max_bytes:
        raise FileRefused(f"more than {max_bytes} bytes")
    return data
