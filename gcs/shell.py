"""What every ground-station command shares: its error, a clean stop, MAVLink names as printed.

Exit codes of ``python -m gcs``: 0 done; 1 :class:`ToolError` (refused by the vehicle, no
answer, or no vehicle); 2 bad arguments (:class:`mavlink_dialect.cliargs.UsageError`).
A long-running command stops cleanly on SIGINT or SIGTERM (:func:`stop_signals`) or after
its ``--duration`` (:func:`wait_stop`).
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
from typing import Any

from autopilot import modes
from mavlink_dialect import mavlink


class ToolError(RuntimeError):
    """The vehicle refused, did not answer, or is not there (exit code 1)."""


@contextlib.contextmanager
def stop_signals() -> Any:
    """An event set by SIGINT or SIGTERM (a clean stop), handlers removed afterwards."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    installed = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
            installed.append(sig)
    try:
        yield stop
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)


async def wait_stop(stop: asyncio.Event, duration_s: float | None) -> None:
    """Until ``stop`` is set or ``duration_s`` has passed (None: no limit)."""
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(stop.wait(), duration_s)


def result_name(result: int) -> str:
    """``MAV_RESULT`` name without its prefix, e.g. ``ACCEPTED``."""
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else f"result {result}"


def mode_text(custom_mode: int) -> str:
    """PX4 name of a HEARTBEAT ``custom_mode``, e.g. ``AUTO.LOITER``."""
    return modes.describe(*modes.split_custom_mode(int(custom_mode)))
