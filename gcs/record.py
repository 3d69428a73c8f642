"""``gcs record OUT.tlog``: everything received on the link, as a telemetry log.

Each frame received (exactly the bytes that arrived, as pymavlink keeps them) becomes one
record stamped with the wall-clock Unix time of its reception (us), as QGroundControl's
logs are.  The file is written by :class:`mavlink_dialect.tlog.TlogWriter`, so it is flushed to the
OS every 0.1 s; SIGINT or SIGTERM (or ``--duration``) closes it cleanly.  With
``--system-id`` only that system's frames are kept; otherwise every sender's.  At the
start the parameters are requested once (PARAM_REQUEST_LIST, as QGroundControl does on
connection), so that the log holds the gains and bounds ``gcs plot`` draws.  On a
terminal a status line (:mod:`gcs.progress`) shows the frames so far and the vehicle's
time with its real-time factor.

With ``--zenoh --out-dir DIR`` the command records a whole Zenoh fleet instead, one log per
vehicle (:mod:`gcs.fleet_record`); :func:`cmd_record` checks which and that the options go
together.
"""

from __future__ import annotations

import argparse
import asyncio
import time
from typing import Any

from gcs.connection import connect_endpoint, vehicle_link
from gcs.fleet_record import record_fleet
from gcs.progress import Progress, VehicleClock
from gcs.shell import ToolError, stop_signals, wait_stop
from mavlink_dialect import mavlink
from mavlink_dialect.cliargs import UsageError
from mavlink_dialect.tlog import TlogWriter


class LinkRecorder:
    """Writes the frame of each message received on one link to a tlog."""

    def __init__(self, writer: TlogWriter, system_id: int | None) -> None:
        self.writer = writer
        self.system_id = system_id
        self.frames = 0
        self.clock = VehicleClock()

    def __call__(self, msg: Any) -> None:
        """Take one received message (a :class:`~gcs.connection.VehicleClient` tap)."""
        if self.system_id is not None and msg.get_srcSystem() != self.system_id:
            return
        frame = bytes(msg.get_msgbuf())
        try:
            self.writer.write(time.time_ns() // 1000, frame)
        except ValueError:  # not a whole frame (cannot happen for a parsed message)
            return
        self.frames += 1
        self.clock.take(msg)


async def cmd_record(args: argparse.Namespace) -> int:
    """``record OUT.tlog`` (UDP), or ``record --zenoh --out-dir DIR`` (a Zenoh fleet)."""
    if not args.zenoh:
        if any(getattr(args, name) is not None for name in (
                "zenoh_connect", "zenoh_listen", "zenoh_mode", "zenoh_config")):
            raise UsageError("the --zenoh-* options need --zenoh")
        if args.out is None:
            raise UsageError("give OUT.tlog (or --zenoh --out-dir DIR for a Zenoh fleet)")
        if args.out_dir is not None:
            raise UsageError("--out-dir needs --zenoh")
        return await record_link(args)
    if args.out is not None:
        raise UsageError("with --zenoh give --out-dir DIR (one tlog per vehicle), not OUT.tlog")
    if args.out_dir is None:
        raise UsageError("--zenoh needs --out-dir DIR")
    return await record_fleet(args)


async def record_link(args: argparse.Namespace) -> int:
    """Record the UDP link of ``--connect`` to ``OUT.tlog`` until a stop or ``--duration``."""
    connect_endpoint(args.connect)  # a bad --connect: no file
    try:
        writer = TlogWriter(args.out)
    except OSError as exc:
        raise ToolError(f"cannot write {args.out}: {exc.strerror or exc}") from None
    recorder = LinkRecorder(writer, args.system_id)
    t0 = time.monotonic()
    try:
        # The signals are a clean stop from the first frame recorded (while the vehicle's
        # heartbeat is awaited too): the log is then closed whole.
        with stop_signals() as stop:
            async with vehicle_link(args, tap=recorder) as client:
                # as QGroundControl on connection: the parameters, so the log has the gains
                client.send(mavlink.MAVLink_param_request_list_message(
                    client.target_system, client.target_component))
                progress = Progress()
                waiter = asyncio.create_task(wait_stop(stop, args.duration))
                while not waiter.done():
                    progress.update(f"recording {time.monotonic() - t0:5.1f} s: "
                                    f"{recorder.frames} frames; {recorder.clock.text()}")
                    await asyncio.wait({waiter}, timeout=0.25)
                await waiter
                progress.done()
    finally:
        writer.close()
    print(f"recorded {recorder.frames} frames in {time.monotonic() - t0:.1f} s to {args.out}")
    return 0
