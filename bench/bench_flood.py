"""Benchmark of a garbage flood of the GCS port: ``.venv/bin/python bench/bench_flood.py``.

A real-time stack (simulator and autopilot as child processes) flies armed for
``--seconds`` (10) twice, side by side in time: once quiet, once while a separate process
sends ``--rate`` (200) random datagrams of 60 KB a second to the autopilot's GCS-link port
(defect 10 of issue 10).  For each run it prints, from the autopilot's
BA_CONTROLLER_STATUS (first and last of the run): loops, late loops (period > 1.2
nominal) and their share, the largest period; and the watchdog trips (its "AHRS: no
sample" STATUSTEXTs).  Acceptance (issue 10): 0 watchdog trips under the flood and at
most 2 % late loops more than without it.  Figures depend on the machine's load: no test
asserts them.
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing
import os
import re
import socket
import time
from typing import Any

from gcs.client import GcsClient
from mavlink_dialect import mavlink
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.stack import Stack


def flood(port: int, seconds: float, rate_hz: float, size: int) -> None:
    """Send ``rate_hz`` random datagrams of ``size`` bytes a second for ``seconds``."""
    data = os.urandom(size)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < seconds:
            try:
                s.sendto(data, ("127.0.0.1", port))
            except OSError:
                pass
            k += 1
            time.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))


async def run(seconds: float, rate_hz: float, size: int) -> dict[str, dict[str, float]]:
    """Fly quiet, then flooded; the loop figures of each run."""
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=False)
    await stack.start()
    assembler = StatusTextAssembler()
    trips = [0]
    status: list[Any] = []

    def text(m: Any) -> None:
        got = assembler.add(m)
        if got is not None and "no sample" in got[1]:
            trips[0] += 1

    client.subscribe("STATUSTEXT", text)
    client.subscribe("BA_CONTROLLER_STATUS", lambda m: status.__setitem__(slice(None), [m]))
    out: dict[str, dict[str, float]] = {}
    try:
        assert stack.autopilot is not None
        port = next(int(m.group(1)) for line in stack.autopilot.tail
                    if (m := re.search(r"gcs udp [\d.]+:(\d+)", line)))
        await client.wait_heartbeat(20)
        await client.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                  (mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS, 100_000))
        while await client.arm() != mavlink.MAV_RESULT_ACCEPTED:
            await asyncio.sleep(0.1)
        await asyncio.sleep(1.0)
        for name in ("quiet", "flood"):
            first, trips[0] = status[0], 0
            proc = None
            if name == "flood":
                proc = multiprocessing.Process(target=flood, args=(port, seconds, rate_hz, size))
                proc.start()
            await asyncio.sleep(seconds)
            if proc is not None:
                proc.join()
            await asyncio.sleep(0.5)
            last = status[0]
            loops = last.loop_count - first.loop_count
            late = last.late_count - first.late_count
            out[name] = {"loops": loops, "late": late, "late_pct": 100.0 * late / max(loops, 1),
                         "max_period_ms": last.period_max_s * 1e3, "watchdog_trips": trips[0]}
    finally:
        client.close()
        await stack.stop()
    return out


def main() -> None:
    """Run and print the two runs side by side."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=200.0, help="datagrams per second")
    p.add_argument("--size", type=int, default=60_000, help="bytes per datagram")
    args = p.parse_args()
    res = asyncio.run(run(args.seconds, args.rate, args.size))
    print(f"flood: {args.rate:g} datagrams/s of {args.size} B for {args.seconds:g} s")
    print(f"{'run':6} {'loops':>6} {'late':>5} {'late %':>7} {'max period ms':>14} "
          f"{'watchdog':>9}")
    for name, r in res.items():
        print(f"{name:6} {r['loops']:6.0f} {r['late']:5.0f} {r['late_pct']:7.2f} "
              f"{r['max_period_ms']:14.1f} {r['watchdog_trips']:9.0f}")


if __name__ == "__main__":
    main()
