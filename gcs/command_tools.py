"""``arm``, ``disarm [--force]`` and ``mode NAME``: MAVLink commands checked against their ACK.

A command goes out as COMMAND_LONG (retried on silence, :meth:`GcsClient.command_long`); the
COMMAND_ACK result is printed, and when the vehicle refuses, the STATUSTEXTs it sent meanwhile
(its reasons) are printed too (:func:`run_command`).
"""

from __future__ import annotations

import argparse
import asyncio
from collections.abc import Sequence
from typing import Any

from autopilot import modes
from gcs.client import GcsClient, LinkTimeout
from gcs.connection import vehicle_link
from gcs.shell import ToolError, result_name
from mavlink_dialect import mavlink
from mavlink_dialect.constants import FORCE_ARM_DISARM_MAGIC
from mavlink_dialect.statustext import StatusTextAssembler

STATUSTEXT_GRACE_S = 0.2
_M = mavlink


class TextLog:
    """STATUSTEXTs received while it is subscribed (chunks joined)."""

    def __init__(self, client: GcsClient) -> None:
        self.texts: list[str] = []
        self._assembler = StatusTextAssembler()
        self._undo = client.subscribe("STATUSTEXT", self._take)

    def _take(self, msg: Any) -> None:
        got = self._assembler.add(msg)
        if got is not None:
            self.texts.append(got[1])

    def close(self) -> None:
        """Unsubscribe."""
        self._undo()

    def matching(self, needle: str) -> list[str]:
        """Texts that contain ``needle``."""
        return [t for t in self.texts if needle in t]


async def send_command(client: GcsClient, what: str, command: int,
                       params: Sequence[float]) -> tuple[int, list[str]]:
    """COMMAND_LONG with ACK; prints the result; returns it and the STATUSTEXTs meanwhile."""
    texts = TextLog(client)
    try:
        try:
            result = await client.command_long(command, params)
        except LinkTimeout as exc:
            raise ToolError(f"{what}: {exc}") from None
        await asyncio.sleep(STATUSTEXT_GRACE_S)
    finally:
        texts.close()
    print(f"{what}: {result_name(result)}")
    return result, texts.texts


async def run_command(client: GcsClient, what: str, command: int,
                      params: Sequence[float]) -> int:
    """COMMAND_LONG with ACK, printed, with the vehicle's STATUSTEXTs on a refusal: exit code."""
    result, texts = await send_command(client, what, command, params)
    if result != _M.MAV_RESULT_ACCEPTED:
        for text in texts:
            print(f"vehicle: {text}")
        return 1
    return 0


async def cmd_arm(args: argparse.Namespace) -> int:
    """``arm`` / ``disarm [--force]``: MAV_CMD_COMPONENT_ARM_DISARM."""
    arm = args.command == "arm"
    params = (1.0 if arm else 0.0, FORCE_ARM_DISARM_MAGIC if getattr(args, "force", False) else 0.0)
    async with vehicle_link(args) as client:
        return await run_command(client, "ARM" if arm else "DISARM",
                                 _M.MAV_CMD_COMPONENT_ARM_DISARM, params)


def mode_arg(text: str) -> modes.FlightMode:
    """Argparse type: ``stabilized``, ``offboard`` or ``hold``."""
    try:
        return modes.parse_mode_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def do_set_mode_params(mode: modes.FlightMode) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE p1..p3 for a PX4 custom mode."""
    return (float(_M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode.main_mode),
            float(mode.sub_mode))


async def cmd_mode(args: argparse.Namespace) -> int:
    """``mode NAME``: MAV_CMD_DO_SET_MODE with the PX4 main and sub mode."""
    mode: modes.FlightMode = args.mode
    async with vehicle_link(args) as client:
        return await run_command(client, f"MODE {mode.px4_name}", _M.MAV_CMD_DO_SET_MODE,
                                 do_set_mode_params(mode))
