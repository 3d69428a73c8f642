"""``disturb``: a torque and force disturbance injected into the simulator, through the vehicle.

Sent as our BA_DISTURBANCE message (body or world frame; now, at a simulated time ``--at``,
or ``--after-release`` seconds after the simulator's release, time_base RELEASE: sent
before arming, it acts from the release period on), or with ``--via command`` as
COMMAND_LONG MAV_CMD_BA_DISTURBANCE (body frame, now) checked against its COMMAND_ACK.
The autopilot forwards either to the simulator, which confirms with a STATUSTEXT
``sim: disturbance ...``; it is waited for and printed.
"""

from __future__ import annotations

import argparse
import asyncio
import time

from gcs.command_tools import TextLog, run_command
from gcs.connection import vehicle_link
from gcs.shell import ToolError
from mavlink_dialect import mavlink
from mavlink_dialect.cliargs import UsageError

DISTURB_ANSWER_S = 2.0
_M = mavlink


FLOAT32_MAX = 3.4028234663852886e38
"""The largest finite float32: the wire's type of the torque, force and duration."""

async def cmd_disturb(args: argparse.Namespace) -> int:
    """``disturb``: BA_DISTURBANCE, or MAV_CMD_BA_DISTURBANCE with its ACK (``--via command``)."""
    torque, force = args.torque, args.force
    if args.at is not None and args.after_release is not None:
        raise UsageError("give one of --at (simulated time) and --after-release")
    if args.via == "command" and (args.frame != "body" or args.at is not None
                                  or args.after_release is not None):
        raise UsageError("--via command applies a body-frame disturbance now: "
                         "no --frame world, no --at, no --after-release")
    for name, value in (("--at", args.at), ("--after-release", args.after_release)):
        if value is not None and round(value * 1e6) >= 2**64:  # uint64 us on the wire
            raise UsageError(f"{name} {value:g} s does not fit BA_DISTURBANCE's "
                             f"start_time_usec (uint64 microseconds)")
    for name, values in (("--torque", torque), ("--force", force),
                         ("--duration", (args.duration,))):
        if any(abs(v) > FLOAT32_MAX for v in values):  # float on the wire
            raise UsageError(f"{name}: beyond a float32 ({FLOAT32_MAX:.3g}), cannot be sent")
    frame = (_M.BA_DISTURBANCE_FRAME_WORLD_NED if args.frame == "world"
             else _M.BA_DISTURBANCE_FRAME_BODY_FRD)
    async with vehicle_link(args) as client:
        texts = TextLog(client)
        try:
            if args.via == "command":
                code = await run_command(client, "BA_DISTURBANCE command",
                                         _M.MAV_CMD_BA_DISTURBANCE,
                                         (*torque, *force, args.duration))
            else:
                after_release = args.after_release is not None
                at = args.after_release if after_release else args.at
                client.disturbance(torque, force, duration_s=args.duration,
                                   start_time_usec=0 if at is None else round(at * 1e6),
                                   frame=frame, time_base=(
                                       _M.BA_DISTURBANCE_TIME_BASE_RELEASE if after_release
                                       else _M.BA_DISTURBANCE_TIME_BASE_SIMULATION))
                code = 0
            deadline = time.monotonic() + DISTURB_ANSWER_S
            while time.monotonic() < deadline and not texts.matching("disturbance"):
                await asyncio.sleep(0.02)
        finally:
            texts.close()
    answers = texts.matching("disturbance")
    for text in answers:
        print(f"vehicle: {text}")
    if any("rejected" in t or "no simulator" in t for t in answers):
        return 1
    if args.via == "message" and not answers:
        raise ToolError(f"no confirmation of the disturbance within {DISTURB_ANSWER_S:g} s")
    return code
