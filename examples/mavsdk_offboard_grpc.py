"""The same roll step with the older MAVSDK-Python API (``pip install mavsdk-grpc``).

    python examples/mavsdk_offboard_grpc.py --connect udpin://127.0.0.1:14540

Scripts written for MAVSDK-Python before version 4 (``from mavsdk import System``) run
unchanged with ``import mavsdk_grpc as mavsdk``: the package starts its own
``mavsdk_server`` (here on a free gRPC port, so that two scripts can run at once).
"""

import argparse
import asyncio
import socket
import sys
import time

import mavsdk_grpc as mavsdk
from mavsdk_grpc.offboard import Attitude


def free_port() -> int:
    """A free TCP port on 127.0.0.1 for this script's mavsdk_server."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def fly(url: str, roll_deg: float, tolerance_deg: float) -> bool:
    """Arm, hold ``roll_deg`` in OFFBOARD until reached, Hold, disarm; True if reached."""
    drone = mavsdk.System(port=free_port())
    await drone.connect(system_address=url)
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    hover = await drone.param.get_param_float("MPC_THR_HOVER")
    await drone.action.arm()
    await drone.offboard.set_attitude(Attitude(roll_deg, 0.0, 0.0, hover))  # before start
    await drone.offboard.start()
    reached, deadline = None, time.monotonic() + 8.0
    async for euler in drone.telemetry.attitude_euler():
        await drone.offboard.set_attitude(Attitude(roll_deg, 0.0, 0.0, hover))
        if abs(euler.roll_deg - roll_deg) <= tolerance_deg:
            reached = euler.roll_deg
            break
        if time.monotonic() > deadline:
            break
    await drone.offboard.stop()
    await drone.action.disarm()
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
