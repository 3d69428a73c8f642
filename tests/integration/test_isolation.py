"""Isolation of the control step (issue 10, item 1): its side functions fail alone.

Real processes over real sockets on 127.0.0.1 (:class:`sitl.stack.Stack`); nothing of
ours is mocked.  Defect 1: the flight log on a full disk (a 64 KiB tmpfs, mounted by the
test when it runs as root on Linux).  Defect 11: the loop statistics across a stall of the
simulator (SIGSTOP) count it, and nothing resets them.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import pytest

from gcs.client import GcsClient
from mavlink_dialect import mavlink
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.stack import Stack

_M = mavlink
TINY_DISK = "64k"


class Texts:
    """Every STATUSTEXT the ground station received (MAVLink 2 chunks joined)."""

    def __init__(self, client: GcsClient) -> None:
        self.texts: list[tuple[int, str]] = []
        self._assembler = StatusTextAssembler()
        client.subscribe("STATUSTEXT", self._take)

    def _take(self, msg: Any) -> None:
        got = self._assembler.add(msg)
        if got is not None:
            self.texts.append((int(msg.severity), got[1]))

    def having(self, part: str, start: int = 0) -> list[tuple[int, str]]:
        return [t for t in self.texts[start:] if part in t[1]]

    async def wait(self, part: str, timeout_s: float, start: int = 0) -> tuple[int, str]:
        """The first text containing ``part`` from index ``start`` on (waited for)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self.having(part, start):
            assert loop.time() < deadline, \
                f"no STATUSTEXT with {part!r} in {timeout_s} s; got {self.texts[start:]}"
            await asyncio.sleep(0.05)
        return self.having(part, start)[0]


async def request(client: GcsClient, msg_id: int, kind: str, timeout_s: float = 5.0) -> Any:
    """MAV_CMD_REQUEST_MESSAGE: the ACCEPTED ack (asserted), then the message itself."""
    waiter = asyncio.create_task(client.wait_message(kind, timeout_s))
    await asyncio.sleep(0)
    try:
        result = await client.command_long(_M.MAV_CMD_REQUEST_MESSAGE, (msg_id,))
        assert result == _M.MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE {kind}: result {result}"
        return await waiter
    finally:
        waiter.cancel()


async def arm(client: GcsClient) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + 15.0
    while (result := await client.arm()) != _M.MAV_RESULT_ACCEPTED:
        assert result == _M.MAV_RESULT_TEMPORARILY_REJECTED, f"arming: result {result}"
        assert loop.time() < deadline, "arming still refused"
        await asyncio.sleep(0.05)


@contextlib.asynccontextmanager
async def flying(*, lockstep: bool, log_dir: Path | None = None
                 ) -> AsyncIterator[tuple[Stack, GcsClient, Texts]]:
    """A simulator and an autopilot, armed, for one ground station; all stopped after."""
    client = await GcsClient(("127.0.0.1", 0)).open()
    texts = Texts(client)
    stack = Stack(gcs_port=client.local[1], lockstep=lockstep,
                  log_dir=None if log_dir is None else str(log_dir))
    try:
        await stack.start()
        await client.wait_heartbeat(20.0)
        await arm(client)
        yield stack, client, texts
    finally:
        client.close()
        for child in (stack.sim, stack.autopilot):
            if child is not None and child.process.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(child.process.pid, signal.SIGCONT)
        await stack.stop()


def no_tracebacks(stack: Stack) -> None:
    assert stack.autopilot is not None
    tail = list(stack.autopilot.tail)
    assert not [line for line in tail if "Traceback" in line or "handler failed" in line], \
        "\n".join(tail)


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    """A folder on a 64 KiB tmpfs: a disk that fills in a second of logging."""
    if sys.platform != "linux" or os.geteuid() != 0:
        pytest.skip("mounting a tiny tmpfs needs root on Linux (the unit tests write to "
                    "/dev/full instead)")
    path = tmp_path / "tiny"
    path.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={TINY_DISK}", "tmpfs",
                           str(path)], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.strip() or done.returncode}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True, check=False)


# ============================================================================ defect 1
@pytest.mark.timeout(90)
@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
async def test_a_full_log_disk_stops_the_log_not_the_control(tiny_disk: Path,
                                                             lockstep: bool) -> None:
    """A flight logging to a 64 KiB disk (full within seconds): the log stops with one
    STATUSTEXT, the vehicle keeps stepping and answering, SYS_STATUS shows the logging
    unhealthy."""
    async with flying(lockstep=lockstep, log_dir=tiny_disk) as (stack, client, texts):
        severity, text = await texts.wait("log:", 30.0)
        assert "logging stopped" in text and "No space left on device" in text, text
        assert severity <= _M.MAV_SEVERITY_ERROR, severity
        logs = list(tiny_disk.glob("*.tlog"))
        assert len(logs) == 1, logs

        first = await request(client, _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
                              "BA_CONTROLLER_STATUS")
        await asyncio.sleep(1.0)
        heartbeat = await request(client, _M.MAVLINK_MSG_ID_HEARTBEAT, "HEARTBEAT")
        status = await request(client, _M.MAVLINK_MSG_ID_SYS_STATUS, "SYS_STATUS")
        later = await request(client, _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
                              "BA_CONTROLLER_STATUS")
        assert later.loop_count > first.loop_count + 10, (first.loop_count, later.loop_count)
        assert heartbeat.system_status == _M.MAV_STATE_ACTIVE, heartbeat
        assert heartbeat.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED, heartbeat
        logging_bit = _M.MAV_SYS_STATUS_LOGGING
        assert status.onboard_control_sensors_present & logging_bit, status
        assert not status.onboard_control_sensors_health & logging_bit, status
        assert status.onboard_control_sensors_health & _M.MAV_SYS_STATUS_AHRS, status
        # still commanded: disarm and arm again are acknowledged
        assert await client.arm(False) == _M.MAV_RESULT_ACCEPTED
        await arm(client)
        assert len(texts.having("log:")) == 1, texts.texts
        no_tracebacks(stack)
        assert stack.autopilot is not None
        assert [line for line in stack.autopilot.tail if "log: write failed" in line], \
            list(stack.autopilot.tail)  # and in the process log (stderr)
        assert logs[0].stat().st_size <= 64 * 1024


# ============================================================================ defect 11
@pytest.mark.timeout(90)
async def test_a_stall_of_the_simulator_stays_in_the_loop_statistics() -> None:
    """Real time, the simulator stopped (SIGSTOP) for 0.3 s: the watchdog trips, and the
    controller status counts it (``watchdog_trips``), the period across the stall is late
    and the maximum; no figure ever goes back (nothing resets them)."""
    async with flying(lockstep=False) as (stack, client, texts):
        rows: list[Any] = []
        client.subscribe("BA_CONTROLLER_STATUS", rows.append)
        result = await client.command_long(
            _M.MAV_CMD_SET_MESSAGE_INTERVAL, (_M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS, 50_000))
        assert result == _M.MAV_RESULT_ACCEPTED
        await asyncio.sleep(0.5)
        before = await request(client, _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
                               "BA_CONTROLLER_STATUS")
        assert stack.sim is not None
        loop = asyncio.get_running_loop()
        mark = len(texts.texts)
        os.kill(stack.sim.process.pid, signal.SIGSTOP)
        stopped_at = loop.time()
        try:
            await texts.wait("AHRS: no sample", 10.0, mark)
            await asyncio.sleep(max(0.0, 0.3 - (loop.time() - stopped_at)))
        finally:
            os.kill(stack.sim.process.pid, signal.SIGCONT)
        await texts.wait("samples resumed", 10.0, mark)
        await asyncio.sleep(0.5)
        after = await request(client, _M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
                              "BA_CONTROLLER_STATUS")
        period_s = 1.0 / 76.0
        # (a busy machine may stall the simulator before too: counts, not exact values)
        assert after.watchdog_trips >= before.watchdog_trips + 1, (before, after)
        assert after.late_count >= before.late_count + 1, (before, after)
        # the watchdog saw no sample for 3 periods: the period across the stall is longer
        assert after.period_max_s > 3 * period_s, after
        assert after.loop_count > before.loop_count, (before, after)
        for name in ("loop_count", "late_count", "watchdog_trips"):
            values = [getattr(r, name) for r in rows]
            assert all(b >= a for a, b in zip(values, values[1:], strict=False)), \
                f"{name} went back: {values}"
        maxima = [r.period_max_s for r in rows]
        assert all(b >= a for a, b in zip(maxima, maxima[1:], strict=False)), maxima
        no_tracebacks(stack)
