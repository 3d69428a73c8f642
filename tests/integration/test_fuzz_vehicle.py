"""Fuzzing the GCS port of a flying vehicle (item 7 of issue 10): no crash, no traceback.

A real-time simulator and autopilot (:class:`sitl.stack.Stack`) fly armed; a few thousand
frames of :class:`mavlink_dialect.fuzz.FrameFuzzer` (every message id with random and
extreme fields, and malformed frames) go to the autopilot's GCS-link port from a socket of
their own, in a thread.  Then: the autopilot is alive, printed no traceback, answers a
COMMAND_LONG, and its control loop kept running (``BA_CONTROLLER_STATUS.loop_count``,
fetched with MAV_CMD_REQUEST_MESSAGE, advanced).  The parameters the fuzz changed are
printed (``-s``), not asserted: with signing off a valid PARAM_SET is allowed to work.
"""

from __future__ import annotations

import asyncio
import re
import sys
import time
from typing import Any

import pytest

from gcs.client import GcsClient
from gcs.param_tool import list_params
from mavlink_dialect import mavlink
from mavlink_dialect.fuzz import FrameFuzzer, send_udp
from sitl.stack import Stack

FRAMES = 3000
RATE_HZ = 2000.0


async def controller_status(client: GcsClient, timeout_s: float = 5.0) -> Any:
    """BA_CONTROLLER_STATUS on request (MAV_CMD_REQUEST_MESSAGE), the ack checked."""
    msg_id = mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS
    deadline = time.monotonic() + timeout_s * 4
    while True:
        waiter = asyncio.create_task(client.wait_message("BA_CONTROLLER_STATUS", timeout_s))
        await asyncio.sleep(0)
        try:
            result = await client.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, (msg_id,))
            assert result == mavlink.MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE: result {result}"
            return await waiter
        except TimeoutError:
            assert time.monotonic() < deadline, "no BA_CONTROLLER_STATUS on request"
        finally:
            waiter.cancel()


def gcs_link_port(stack: Stack) -> int:
    assert stack.autopilot is not None
    for line in stack.autopilot.tail:
        match = re.search(r"gcs udp [\d.]+:(\d+)", line)
        if match:
            return int(match.group(1))
    raise AssertionError("no 'gcs udp' in the autopilot's first line")


@pytest.mark.timeout(240)
async def test_fuzzed_gcs_port_of_a_flying_vehicle() -> None:
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=False)
    try:
        await stack.start()
        await client.wait_heartbeat(20.0)
        deadline = time.monotonic() + 20.0
        while (await client.arm(True)) != mavlink.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < deadline, "arming refused"
            await asyncio.sleep(0.1)
        before = {p.name: p.value for p in await list_params(client)}
        status0 = await controller_status(client)
        fuzzer = FrameFuzzer(2026)
        sent = await asyncio.to_thread(send_udp, ("127.0.0.1", gcs_link_port(stack)), fuzzer,
                                       FRAMES, rate_hz=RATE_HZ,
                                       deadline_s=time.monotonic() + 120.0)
        assert sent >= FRAMES // 2, f"only {sent} frames sent"
        ap = stack.autopilot
        assert ap is not None and ap.process.returncode is None, (
            f"the autopilot exited: {ap.error_text() if ap else ''}")
        status1 = await controller_status(client)  # a COMMAND_LONG answered after the fuzz
        assert status1.loop_count > status0.loop_count, "the control loop stopped"
        after = {p.name: p.value for p in await list_params(client)}
        changed = sorted(n for n in before.keys() | after.keys()
                         if before.get(n) != after.get(n))
        print(f"[figure] fuzz.test = frames {sent} ({dict(fuzzer.made)}), loops "
              f"{status1.loop_count - status0.loop_count}, late "
              f"{status1.late_count - status0.late_count}, watchdog trips "
              f"{status1.watchdog_trips - status0.watchdog_trips}, parameters changed "
              f"{changed}", file=sys.stderr)
        assert ap.tracebacks == 0, ap.error_text()
    finally:
        client.close()
        await stack.stop()
    assert stack.autopilot is not None and stack.autopilot.tracebacks == 0, (
        stack.autopilot.error_text())
    assert stack.sim is not None and stack.sim.tracebacks == 0, stack.sim.error_text()
