"""Fly a roll step in OFFBOARD with MAVSDK 4, the native binding (``pip install mavsdk``).

    python examples/mavsdk_offboard_native.py --connect udpin://127.0.0.1:14540

Connects where PX4's offboard API listens (the autopilot's API link), arms, streams a
roll setpoint at the hover thrust, switches to OFFBOARD, waits until the roll is reached,
then stops offboard (Hold) and disarms.  Prints the roll reached; exit code 1 if it is not.
"""

import argparse
import asyncio
import sys
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync


async def fly(url: str, roll_deg: float, tolerance_deg: float) -> bool:
    """Arm, hold ``roll_deg`` in OFFBOARD until reached, Hold, disarm; True if reached."""
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(url)
        vehicle = await sdk.first_autopilot(timeout_s=10.0)
        if vehicle is None:
            print(f"no autopilot on {url}", file=sys.stderr)
            return False
        action, offboard = ActionAsync(vehicle), OffboardAsync(vehicle)
        telemetry, param = TelemetryAsync(vehicle), ParamAsync(vehicle)
        hover = await param.get_param_float("MPC_THR_HOVER")
        await action.arm()
        await offboard.set_attitude(Attitude(roll_deg, 0.0, 0.0, hover))  # before start
        await offboard.start()
        reached, deadline = None, time.monotonic() + 8.0
        while time.monotonic() < deadline:
            await offboard.set_attitude(Attitude(roll_deg, 0.0, 0.0, hover))
            roll = (await telemetry.attitude_euler()).roll_deg
            if abs(roll - roll_deg) <= tolerance_deg:
                reached = roll
                break
            await asyncio.sleep(0.05)
        await offboard.stop()
        await action.disarm()
        print(f"roll reached: {reached if reached is None else round(reached, 2)} deg "
              f"(asked {roll_deg} deg)")
        return reached is not None


def main() -> int:
    """Parse the options and fly."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--connect", default="udpin://127.0.0.1:14540", help="MAVSDK URL")
    p.add_argument("--roll-deg", type=float, default=15.0, help="roll setpoint (deg)")
    p.add_argument("--tolerance-deg", type=float, default=2.0, help="reached within (deg)")
    args = p.parse_args()
    return 0 if asyncio.run(fly(args.connect, args.roll_deg, args.tolerance_deg)) else 1


if __name__ == "__main__":
    sys.exit(main())
