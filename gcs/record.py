"""``gcs record OUT.tlog``: everything received on the link, as a telemetry log.

Each frame received (exactly the bytes that arrived, as pymavlink keeps them) becomes one
record stamped with the wall-clock Unix time of its reception (us), as QGroundControl's
logs are.  The file is written by :class:`mavlink_dialect.tlog.TlogWriter`, so it is flushed to the
OS every 0.1 s; SIGINT or SIGTERM (or ``--duration``) closes it cleanly.  With
``--system-id`` only that system's frames are kept; otherwise every sender's.  At the
start the parameters are requested once (PARAM_REQUEST_LIST, as QGroundControl does on
connection), so that the log holds the gains and bounds ``gcs plot`` draws.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from gcs.tools import ToolError, listen_address, stop_signals, vehicle_link, wait_stop
from mavlink_dialect import mavlink
from mavlink_dialect.tlog import TlogWriter


class Recorder:
    """Writes each received message's frame to a tlog."""

    def __init__(self, writer: TlogWriter, system_id: int | None) -> None:
        self.writer = writer
        self.system_id = system_id
        self.frames = 0

    def __call__(self, msg: Any) -> None:
        """Take one received message (a :class:`~gcs.tools.VehicleClient` tap)."""
        if self.system_id is not None and msg.get_srcSystem() != self.system_id:
            return
        frame = bytes(msg.get_msgbuf())
        try:
            self.writer.write(time.time_ns() // 1000, frame)
        except ValueError:  # not a whole frame (cannot happen for a parsed message)
            return
        self.frames += 1


async def cmd_record(args: argparse.Namespace) -> int:
    """``record OUT.tlog [--duration S]``."""
    listen_address(args.connect)  # a bad --connect: no file
    try:
        writer = TlogWriter(args.out)
    except OSError as exc:
        raise ToolError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    recorder = Recorder(writer, args.system_id)
    t0 = time.monotonic()
    try:
        async with vehicle_link(args, tap=recorder) as client:
            # as QGroundControl on connection: the parameters, so the log has the gains
            client.send(mavlink.MAVLink_param_request_list_message(client.target_system,
                                                                   client.target_component))
            with stop_signals() as stop:
                await wait_stop(stop, args.duration)
    finally:
        writer.close()
    print(f"recorded {recorder.frames} frames in {time.monotonic() - t0:.1f} s to {args.out}")
    return 0
