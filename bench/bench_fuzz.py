"""Benchmark: fuzz the GCS port of a flying vehicle: ``.venv/bin/python bench/bench_fuzz.py``.

A real-time stack (simulator and autopilot as child processes, :class:`sitl.stack.Stack`)
is armed; then ``--count`` (10^6) frames of :class:`mavlink_dialect.fuzz.FrameFuzzer`
(seed ``--seed``) are sent at ``--rate`` (10,000) frames/s to the autopilot's GCS-link
port, from a separate process.  Printed (item 7 of issue 10): frames sent (by kind),
crashes (children that exited: must be 0), tracebacks on their output (0), loops, late
loops and watchdog trips during the fuzz (``BA_CONTROLLER_STATUS`` before and after,
fetched with MAV_CMD_REQUEST_MESSAGE; its counters are never reset), the largest loop
period, the parameters changed (the whole list read before and after), the wall time.
Figures depend on the machine's load: no test asserts them.  ``--autopilot-arg`` passes
options to the autopilot (repeatable).  ``--signing``: the vehicle and this ground
station share a random MAVLink 2 signing key (the fuzz frames are not signed with it), and
the state changes are reported too: parameters, mode and armed state (must all be 0).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import re
import secrets
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from gcs.client import GcsClient
from gcs.param_tool import list_params
from mavlink_dialect import mavlink
from mavlink_dialect.fuzz import KINDS, WEIGHTS, FrameFuzzer, send_udp
from mavlink_dialect.signing import KeyFile
from sitl.stack import Stack


def fuzz_process(port: int, count: int, seed: int, rate_hz: float, kinds: list[str],
                 out: Any) -> None:
    """In a child process: send the frames, put (frames sent, frames by kind) on ``out``."""
    weights = {k: w for k, w in WEIGHTS.items() if not kinds or k in kinds}
    fuzzer = FrameFuzzer(seed, weights=weights)
    sent = send_udp(("127.0.0.1", port), fuzzer, count, rate_hz=rate_hz)
    out.put((sent, dict(fuzzer.made)))


async def status(client: GcsClient) -> Any:
    """BA_CONTROLLER_STATUS on request (MAV_CMD_REQUEST_MESSAGE)."""
    for _ in range(10):
        waiter = asyncio.create_task(client.wait_message("BA_CONTROLLER_STATUS", 3.0))
        await asyncio.sleep(0)
        try:
            await client.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE,
                                      (mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,))
            return await waiter
        except TimeoutError:
            continue
        finally:
            waiter.cancel()
    raise RuntimeError("no BA_CONTROLLER_STATUS on request")


def signing_keys(folder: Path) -> tuple[KeyFile, Path]:
    """One random key in two key files: the ground station's, and the vehicle's path."""
    key = secrets.token_bytes(32)
    ours = KeyFile(folder / "gcs.key", key)
    ours.save()
    KeyFile(folder / "vehicle.key", key).save()
    return ours, folder / "vehicle.key"


async def run(args: argparse.Namespace, folder: Path) -> dict[str, Any]:
    """Fly, fuzz, measure."""
    autopilot_args = list(args.autopilot_arg)
    keys = None
    if args.signing:
        keys, vehicle_key = signing_keys(folder)
        autopilot_args += ["--signing-key", str(vehicle_key)]
    client = await GcsClient(("127.0.0.1", 0), signing=keys).open()
    heartbeats: list[Any] = []
    client.subscribe("HEARTBEAT", heartbeats.append)
    stack = Stack(gcs_port=client.local[1], lockstep=False, autopilot_args=autopilot_args)
    try:
        await stack.start()
        await client.wait_heartbeat(20.0)
        while (await client.arm(True)) != mavlink.MAV_RESULT_ACCEPTED:
            await asyncio.sleep(0.1)
        assert stack.autopilot is not None and stack.sim is not None
        port = next(int(m.group(1)) for line in stack.autopilot.tail
                    if (m := re.search(r"gcs udp [\d.]+:(\d+)", line)))
        before = {p.name: p.value for p in await list_params(client)}
        s0 = await status(client)
        await asyncio.sleep(1.5)  # a HEARTBEAT sent after the arming
        hb0 = heartbeats[-1]
        queue: Any = multiprocessing.Queue()
        proc = multiprocessing.Process(target=fuzz_process, daemon=True,
                                       args=(port, args.count, args.seed, args.rate, args.kind,
                                             queue))
        t0 = time.perf_counter()
        proc.start()
        sent, kinds = await asyncio.to_thread(queue.get)
        wall = time.perf_counter() - t0
        await asyncio.to_thread(proc.join)
        crashes = sum(c.process.returncode is not None for c in (stack.autopilot, stack.sim))
        s1 = await status(client) if crashes == 0 else None
        after = {p.name: p.value for p in await list_params(client)} if crashes == 0 else {}
        await asyncio.sleep(1.5)  # a fresh HEARTBEAT
        hb1 = heartbeats[-1]
    finally:
        client.close()
        await stack.stop()
    changed = sorted(n for n in before.keys() | after.keys() if before.get(n) != after.get(n))
    return {
        "frames_sent": sent, "frames_by_kind": kinds, "fuzz_wall_s": round(wall, 1),
        "crashes": crashes,
        "tracebacks": stack.autopilot.tracebacks + stack.sim.tracebacks,
        "loops": None if s1 is None else s1.loop_count - s0.loop_count,
        "late_loops": None if s1 is None else s1.late_count - s0.late_count,
        "watchdog_trips": None if s1 is None else s1.watchdog_trips - s0.watchdog_trips,
        "period_max_s": None if s1 is None else round(s1.period_max_s, 4),
        "parameters_changed": {n: [before.get(n), after.get(n)] for n in changed},
        "mode_changed": (hb0.custom_mode, hb1.custom_mode) if hb0.custom_mode != hb1.custom_mode
        else None,
        "armed_changed": bool((hb0.base_mode ^ hb1.base_mode)
                              & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
        "signing": args.signing,
    }


def main() -> int:
    """Entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=1_000_000, help="frames (default 10^6)")
    p.add_argument("--rate", type=float, default=10_000.0, help="frames/s (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="fuzzer seed (default 0)")
    p.add_argument("--kind", action="append", default=[], choices=KINDS,
                   help="only frames of this kind (repeatable; default: all kinds)")
    p.add_argument("--autopilot-arg", action="append", default=[], metavar="ARG",
                   help="extra autopilot option (repeatable)")
    p.add_argument("--signing", action="store_true",
                   help="vehicle and ground station sign with a shared random key")
    args = p.parse_args()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        result = asyncio.run(run(args, Path(folder)))
    result["total_wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(result, indent=2))
    return 0 if result["crashes"] == 0 and result["tracebacks"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
