"""The autopilot's flight log: every frame sent and received, in one ``.tlog`` per run.

Records are stamped in Unix time (us), as stock tools (``mavlogdump.py``, ``mavsummarize.py``)
expect: the wall-clock time when the log opens, taken once, plus the autopilot clock's
advance since then (simulated time in lockstep; in real time the monotonic clock, so the
stamps never jump with a clock adjustment).  Differences of stamps are the autopilot's
time, as before, which is all ``gcs check-replay`` and ``gcs plot`` use.  The file is
``<log_dir>/<UTC stamp>-sys<sysid>.tlog`` (``-2``, ``-3``... when that name exists); every
parameter is logged at the start.  Without a log folder nothing is written.  What the
process logs, per control step and in this order: the simulator's HIL_STATE_QUATERNION and
ATTITUDE_QUATERNION (the sample), the HIL_ACTUATOR_CONTROLS answer, the ATTITUDE_TARGET the
law tracked and the BA_CONTROLLER_STATUS (logged every step whatever the stream rates), then
the streamed telemetry; every parameter at the start and on each change.  That is what
``gcs check-replay`` needs to re-run the law exactly.

The log is a side function that fails alone (as PX4's logger, which writes from a thread
of its own): a write only queues the record (:class:`~mavlink_dialect.tlog.SpooledTlogWriter`)
and never raises nor waits for the disk.  The first failed write (the disk is full, EIO)
stops the logging, and is said once: ``report`` (a STATUSTEXT from the process) gets one
line, in the event loop; the vehicle state's ``logging`` (SYS_STATUS's logging bit) turns
False.  Records dropped for want of room (a slow disk) are said once too.  A folder that
cannot be written at the start is a start-up error (bad input), not a degradation.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from autopilot.state import VehicleState
from mavlink_dialect import mavlink
from mavlink_dialect.links import encode_frame, make_codec
from mavlink_dialect.tlog import SpooledTlogWriter

log = logging.getLogger("autopilot")


class FlightLog:
    """The flight log of one vehicle (a no-op until :meth:`open` with a folder)."""

    def __init__(self, system_id: int, component_id: int,
                 state: VehicleState | None = None) -> None:
        self.system_id = system_id
        self.state = state
        """Where the health of the logging is shown (``state.logging``), if given."""
        self.writer: SpooledTlogWriter | None = None
        self.active = False
        """True while records are written (opened, not failed, not closed)."""
        self.failure: str | None = None
        """Why the logging stopped (None while it is healthy or was never started)."""
        self._codec = make_codec(system_id, component_id)
        self._report: Callable[[int, str], None] = _log_text
        self._write: Callable[[int, bytes], None] = _nothing
        self._loop: asyncio.AbstractEventLoop | None = None
        self.offset_us = 0
        """Unix time (us) of autopilot time 0: what is added to every stamp."""

    def open(self, log_dir: Path, t_us: int, first: Iterable[Any] = (), *,
             report: Callable[[int, str], None] | None = None) -> Path:
        """Start the log in ``log_dir`` and write the messages ``first`` (the parameters).

        ``report(severity, text)``: called in the event loop with a MAV_SEVERITY and the text
        of a failure (once), or of the first records dropped (default: the process log).
        Raises OSError when the file cannot be created: a start-up error (a ``--log-dir``
        that cannot be written), unlike a failure once it is written, which only stops it.
        """
        if report is not None:
            self._report = report
        with contextlib.suppress(RuntimeError):
            self._loop = asyncio.get_running_loop()
        wall_us = time.time_ns() // 1000
        self.offset_us = wall_us - t_us
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(wall_us * 1e-6))
        path = Path(log_dir) / f"{stamp}-sys{self.system_id}.tlog"
        n = 1
        while path.exists():
            n += 1
            path = path.with_name(f"{stamp}-sys{self.system_id}-{n}.tlog")
        self.writer = SpooledTlogWriter(path, on_event=self._from_writer)
        self._write = self.writer.write
        self.active = True
        if self.state is not None:
            self.state.logging = True
        log.info("logging to %s", path)
        for msg in first:
            self.write_message(t_us, msg)
        return path

    def write(self, t_us: int, frame: bytes) -> None:
        """Log one frame as sent or received (never raises, never waits)."""
        if self.active:
            self._write(t_us + self.offset_us, frame)

    def write_message(self, t_us: int, msg: Any) -> None:
        """Log a message that was not sent as such (encoded with the log's own sequence)."""
        if self.active:
            self._write(t_us + self.offset_us, encode_frame(self._codec, msg))

    def close(self) -> None:
        """Write what is queued and close the file."""
        self.active = False
        self._write = _nothing
        if self.writer is not None:
            self.writer.close()
            if self.writer.dropped:
                log.warning("log: %d records dropped", self.writer.dropped)
            self.writer = None

    def _from_writer(self, text: str, stopped: bool) -> None:
        """A text of the writer thread, handed to the event loop."""
        handler = self._failed if stopped else self._dropping
        loop = self._loop
        if loop is None:
            handler(text)
            return
        with contextlib.suppress(RuntimeError):  # the loop closed: the process is stopping
            loop.call_soon_threadsafe(handler, text)

    def _dropping(self, text: str) -> None:
        self._report(mavlink.MAV_SEVERITY_WARNING, text)

    def _failed(self, text: str) -> None:
        if self.failure is not None:
            return
        self.failure = text
        self.active = False
        self._write = _nothing
        if self.state is not None:
            self.state.logging = False
        self._report(mavlink.MAV_SEVERITY_CRITICAL, text)  # as PX4's logger: critical


def _nothing(t_us: int, frame: bytes) -> None:
    return


def _log_text(severity: int, text: str) -> None:
    log.warning("%s", text)
