"""What the fleet benchmarks share: arming a fleet, the pids of its processes, their CPU.

Used by ``bench_zenoh.py`` and ``bench_fleet.py``: arming over Zenoh, the pids in
``sitl fleet``'s start-up lines, and each process's user and system CPU and context
switches (``/proc``, every thread).
"""

from __future__ import annotations

import asyncio
import os
import re
import signal
import time
from collections.abc import Iterable
from typing import Any

import zenoh

from mavlink_dialect import mavlink as M


def fleet_pids(lines: Iterable[str]) -> dict[str, list[int]]:
    """The pids in ``sitl fleet``'s start-up lines: simulators, autopilots, router.

    One simulator for ``sitl serve --vehicles N`` (the default), else one per vehicle.
    """
    pids: dict[str, list[int]] = {"simulators": [], "autopilots": [], "router": []}
    for line in lines:
        m = re.search(r"vehicle \d+: .*\(pid (\d+)\), autopilot pid (\d+)", line)
        if m:
            if int(m.group(1)) not in pids["simulators"]:
                pids["simulators"].append(int(m.group(1)))
            pids["autopilots"].append(int(m.group(2)))
        m = re.search(r"router listening .*\(pid (\d+)\)", line)
        if m:
            pids["router"].append(int(m.group(1)))
    return pids


def cpu_split(pid: int) -> tuple[float, float, int, int] | None:
    """User and system CPU seconds of a process so far, and its context switches.

    Voluntary (its wake-ups) and involuntary (preempted), summed over its threads (Linux
    ``/proc``); None when it is gone (no figure, rather than zeros that a difference would
    turn negative).
    """
    tick = os.sysconf("SC_CLK_TCK")
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return None
    vol = invol = 0
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/status") as fh:
                text = fh.read()
        except OSError:
            continue  # a thread that ended meanwhile
        v = re.search(r"^voluntary_ctxt_switches:\s+(\d+)", text, re.M)
        n = re.search(r"^nonvoluntary_ctxt_switches:\s+(\d+)", text, re.M)
        vol += int(v.group(1)) if v else 0
        invol += int(n.group(1)) if n else 0
    return int(fields[11]) / tick, int(fields[12]) / tick, vol, invol


async def arm_fleet(session: zenoh.Session, codec: Any, count: int) -> set[int]:
    """Arm vehicles 1..count over Zenoh (asked again every 0.5 s, 30 s at most): the armed."""
    acks: set[int] = set()

    def on_ack(sample: zenoh.Sample) -> None:
        msg = codec.decode(bytearray(sample.payload.to_bytes()))
        if msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM and msg.result == 0:
            acks.add(msg.get_srcSystem())

    sub = session.declare_subscriber("fleet/*/1/COMMAND_ACK", on_ack)
    t_arm = time.monotonic()
    while len(acks) < count and time.monotonic() - t_arm < 30:
        for sysid in range(1, count + 1):
            if sysid not in acks:
                session.put(f"fleet/{sysid}/in", M.MAVLink_command_long_message(
                    sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0,
                    0).pack(codec))
        await asyncio.sleep(0.5)
    sub.undeclare()
    return acks


async def stop_fleet(session: zenoh.Session | None, proc: asyncio.subprocess.Process) -> None:
    """Close the bench's Zenoh session, then stop ``sitl fleet`` (SIGTERM, 60 s at most)."""
    if session is not None:
        session.close()
    if proc.returncode is None:
        proc.send_signal(signal.SIGTERM)
    await asyncio.wait_for(proc.wait(), 60)
