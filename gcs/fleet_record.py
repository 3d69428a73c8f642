"""``gcs record --zenoh --out-dir DIR``: a whole Zenoh fleet, one ``.tlog`` per vehicle.

Every sample under ``<prefix>/<sysid>/<compid>/<MESSAGE>`` (what the vehicle sends) and
``<prefix>/<sysid>/in`` (what ground stations sent it) becomes records of that vehicle's
log, ``DIR/<UTC stamp>-sys<sysid>.tlog``, opened when the vehicle is first heard; each
record is one frame stamped with the wall-clock Unix time (us) of its reception, as ``gcs
record`` does on UDP. Files are written by :class:`mavlink_dialect.tlog.TlogWriter`
(flushed to the OS every 0.1 s) on the event loop thread. As QGroundControl on connection,
each vehicle is asked for its parameters (PARAM_REQUEST_LIST on its ``in`` key) when first
heard, and again every :data:`PARAM_RETRY_S` until one of its PARAM_VALUE comes (at most
:data:`PARAM_REQUESTS` times: a request put before the vehicle's subscription was matched
is lost), so that the log holds the gains and bounds ``gcs plot`` draws. ``--system-id`` keeps one
vehicle.

The ``record`` command itself (which of the two, and the options that go together) is
:func:`gcs.record.cmd_record`; without ``--zenoh`` it records one UDP link.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gcs.connection import signing_keys
from gcs.shell import ToolError, stop_signals, wait_stop
from mavlink_dialect import mavlink
from mavlink_dialect.constants import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from mavlink_dialect.links import encode_frame, make_codec
from mavlink_dialect.signing import station_signing
from mavlink_dialect.tlog import TlogWriter
from mavlink_dialect.zenoh.keys import COMMAND_CHUNK, command_key, fleet_selector
from mavlink_dialect.zenoh.options import add_zenoh_options, options_from_args

if TYPE_CHECKING:
    from mavlink_dialect.zenoh.node import ZenohNode

log = logging.getLogger("gcs.record")
PARAM_RETRY_S = 0.5
"""Ask a vehicle for its parameters again after this long without a PARAM_VALUE (s): a
vehicle's subscription can match a second after it is first heard on a loaded machine, and
a short recording must still get its parameters (a repeated list costs the vehicle little)."""
PARAM_REQUESTS = 20
"""At most this many PARAM_REQUEST_LIST to one vehicle."""


class FleetRecorder:
    """One :class:`TlogWriter` per vehicle, fed with the fleet's samples."""

    def __init__(self, out_dir: Path, prefix: str, *, system_id: int | None = None,
                 request_params: Any = None) -> None:
        self.out_dir = Path(out_dir)
        self.prefix = prefix
        self.system_id = system_id
        self.request_params = request_params
        self.stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        self.writers: dict[int, TlogWriter] = {}
        self.failed: set[int] = set()
        self.frames = 0
        self._skip = len(prefix) + 1
        self._asked: dict[int, tuple[int, float]] = {}
        """Vehicles still without a PARAM_VALUE: requests sent, and when the last went."""

    def path_for(self, sysid: int) -> Path:
        """A new file for vehicle ``sysid`` (never an existing one)."""
        path = self.out_dir / f"{self.stamp}-sys{sysid}.tlog"
        n = 1
        while path.exists():
            n += 1
            path = self.out_dir / f"{self.stamp}-sys{sysid}-{n}.tlog"
        return path

    def on_sample(self, key: str, payload: bytes) -> None:
        """One sample of the fleet (on the event loop)."""
        end = key.find("/", self._skip)
        chunk = key[self._skip:end]
        if not chunk.isdigit():
            return
        sysid = int(chunk)
        if self.system_id is not None and sysid != self.system_id:
            return
        writer = self.writers.get(sysid)
        if writer is None:
            if sysid in self.failed:
                return
            try:
                writer = self.writers[sysid] = TlogWriter(self.path_for(sysid))
            except OSError as exc:
                self.failed.add(sysid)
                log.error("cannot write the log of system %d in %s: %s", sysid, self.out_dir,
                          exc.strerror or exc)
                return
            if self.request_params is not None:
                self._asked[sysid] = (0, -float("inf"))
        if sysid in self._asked:
            self._ask_params(sysid, key[end + 1:])
        self.frames += writer.write_frames(time.time_ns() // 1000, payload)

    def _ask_params(self, sysid: int, rest: str) -> None:
        """Ask ``sysid`` for its parameters until one of its PARAM_VALUE is seen."""
        if rest.endswith("/PARAM_VALUE"):
            del self._asked[sysid]
            return
        if rest == COMMAND_CHUNK:  # what a ground station sent it: not the vehicle heard
            return
        count, last = self._asked[sysid]
        now = time.monotonic()
        if count >= PARAM_REQUESTS:
            del self._asked[sysid]
        elif now - last >= PARAM_RETRY_S:
            self._asked[sysid] = (count + 1, now)
            self.request_params(sysid)

    def close(self) -> None:
        """Close every log."""
        for writer in self.writers.values():
            writer.close()


def add_options(p: argparse.ArgumentParser) -> None:
    """``--zenoh``, ``--out-dir`` and the Zenoh options, added to ``record``."""
    g = p.add_argument_group("Zenoh", "record a whole fleet from Zenoh instead of one UDP link")
    g.add_argument("--zenoh", action="store_true",
                   help="record every vehicle on Zenoh, one tlog per vehicle (with --out-dir); "
                   "every frame is recorded as it came, signed or not, and --signing-key "
                   "only signs the recorder's parameter requests")
    g.add_argument("--out-dir", metavar="DIR", help="where the per-vehicle tlogs go (--zenoh)")
    add_zenoh_options(g)


async def _say_open(node: ZenohNode) -> None:
    """The second line of a recorder whose session opened after its first line."""
    await node.opened.wait()
    print(f"record: zenoh session open, recording ({node.describe()})", flush=True)


async def record_fleet(args: argparse.Namespace) -> int:
    """Record the fleet until SIGINT, SIGTERM or ``--duration``."""
    out_dir = Path(args.out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ToolError(f"cannot create {out_dir}: {exc.strerror or exc}") from None
    from mavlink_dialect.zenoh.node import ZenohNode  # zenoh: not for the parser

    prefix = args.zenoh_prefix
    keys = signing_keys(args)  # a signing fleet drops an unsigned request
    signing = station_signing(keys)
    node = ZenohNode(options_from_args(args), name="record")
    codec = make_codec(GCS_SYSTEM_ID, GCS_COMPONENT_ID)

    def request_params(sysid: int) -> None:
        msg = mavlink.MAVLink_param_request_list_message(sysid, 0)
        frame = encode_frame(codec, msg) if signing is None else signing.encode(codec, msg)
        node.put(command_key(prefix, sysid), frame)

    recorder = FleetRecorder(out_dir, prefix, system_id=args.system_id,
                             request_params=request_params)
    vehicles = "*" if args.system_id is None else args.system_id
    node.subscribe(fleet_selector(prefix, system_id=vehicles), recorder.on_sample)
    node.subscribe(f"{prefix}/{vehicles}/{COMMAND_CHUNK}", recorder.on_sample)
    t0 = time.monotonic()
    announce: asyncio.Task[None] | None = None
    try:
        await node.start(wait_s=1.0)
        waiting = "" if node.opened.is_set() else " (session not open yet: recording once it is)"
        print(f"record: zenoh {prefix}/{vehicles} ({node.describe()}) -> {out_dir}/{waiting}",
              flush=True)
        if waiting:
            announce = asyncio.create_task(_say_open(node))
        with stop_signals() as stop:
            await wait_stop(stop, args.duration)
    finally:
        if keys is not None:
            keys.close()
        if announce is not None:
            announce.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await announce
        await node.close()
        recorder.close()
    files = ", ".join(f"{w.path.name} ({w.records})" for _, w in sorted(recorder.writers.items()))
    print(f"recorded {recorder.frames} frames of {len(recorder.writers)} vehicle(s) in "
          f"{time.monotonic() - t0:.1f} s to {out_dir}: {files or 'nothing'}")
    return 0
