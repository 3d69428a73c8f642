"""The autopilot's flight log: every frame sent and received, in one ``.tlog`` per run.

Records are stamped with the autopilot clock (simulated time in lockstep).  The file is
``<log_dir>/<UTC stamp>-sys<sysid>.tlog`` (``-2``, ``-3``... when that name exists); every
parameter is logged at the start.  Without a log folder nothing is written.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mavlink_dialect.links import encode_frame, make_codec
from mavlink_dialect.tlog import TlogWriter

log = logging.getLogger("autopilot")


class FlightLog:
    """The flight log of one vehicle (a no-op until :meth:`open` with a folder)."""

    def __init__(self, system_id: int, component_id: int) -> None:
        self.system_id = system_id
        self.writer: TlogWriter | None = None
        self._codec = make_codec(system_id, component_id)

    @property
    def active(self) -> bool:
        """True while a file is open."""
        return self.writer is not None

    def open(self, log_dir: Path, t_us: int, first: Iterable[Any] = ()) -> Path:
        """Start the log in ``log_dir`` and write the messages ``first`` (the parameters)."""
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        path = Path(log_dir) / f"{stamp}-sys{self.system_id}.tlog"
        n = 1
        while path.exists():
            n += 1
            path = path.with_name(f"{stamp}-sys{self.system_id}-{n}.tlog")
        self.writer = TlogWriter(path)
        log.info("logging to %s", path)
        for msg in first:
            self.write_message(t_us, msg)
        return path

    def write(self, t_us: int, frame: bytes) -> None:
        """Log one frame as sent or received."""
        if self.writer is not None:
            self.writer.write(t_us, frame)

    def write_message(self, t_us: int, msg: Any) -> None:
        """Log a message that was not sent as such (encoded with the log's own sequence)."""
        if self.writer is not None:
            self.writer.write(t_us, encode_frame(self._codec, msg))

    def close(self) -> None:
        """Flush and close the file."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None
