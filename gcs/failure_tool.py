"""``failure COMPONENT TYPE [-i N]``: MAV_CMD_INJECT_FAILURE, as PX4's ``failure`` command.

PX4's shell (``failure motor off -i 1``) and MAVSDK's Failure plugin send COMMAND_LONG
``MAV_CMD_INJECT_FAILURE`` (420): param1 the ``FAILURE_UNIT``, param2 the ``FAILURE_TYPE``,
param3 the instance (0, the default: all).  The names are PX4's, read off our dialect's
enums (``FAILURE_UNIT_SENSOR_GYRO`` is ``gyro``, ``FAILURE_UNIT_SYSTEM_MOTOR`` ``motor``,
``FAILURE_TYPE_OFF`` ``off``), so the values are the dialect's own.

The command goes out as ``gcs arm`` does (:meth:`gcs.client.GcsClient.command_long`:
retried on silence, checked against its COMMAND_ACK) and the STATUSTEXTs the vehicle sends
meanwhile are printed with the result, on success too: the simulator carries the failure
out and says so (``sim: failure injected: motor 1 off``).  A refusal (DENIED,
TEMPORARILY_REJECTED, FAILED, UNSUPPORTED) is a one-line error, exit code 1
(:class:`gcs.shell.ToolError`); with ``SYS_FAILURE_EN`` 0 it says how to set it.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import Any

from mavlink_dialect import mavlink as _M

UNIT_PREFIXES = ("FAILURE_UNIT_SENSOR_", "FAILURE_UNIT_SYSTEM_")
TYPE_PREFIXES = ("FAILURE_TYPE_",)
REASON_PREFIXES = ("failure injection", "sim: failure")
"""The vehicle's texts that give a refusal's reason (the autopilot's, the simulator's)."""
MAX_INSTANCE = 255
"""param3 is a uint8 in PX4's command (``-i`` 0..255; the vehicle refuses one it lacks)."""


def enum_names(enum: str, prefixes: Sequence[str]) -> dict[str, int]:
    """PX4's names of a dialect enum's entries: the name after ``prefixes``, lower case.

    In value order; the ``*_ENUM_END`` entry is left out.
    """
    names: dict[str, int] = {}
    for value, entry in sorted(_M.enums[enum].items()):
        prefix = next((p for p in prefixes if entry.name.startswith(p)), None)
        if prefix is not None and not entry.name.endswith("_ENUM_END"):
            names[entry.name.removeprefix(prefix).lower()] = value
    return names


COMPONENTS = enum_names("FAILURE_UNIT", UNIT_PREFIXES)
"""``gyro`` .. ``mavlink_signal``: PX4's ``failure`` components and their FAILURE_UNIT."""
TYPES = enum_names("FAILURE_TYPE", TYPE_PREFIXES)
"""``ok`` .. ``intermittent``: PX4's failure types and their FAILURE_TYPE."""


def instance_arg(text: str) -> int:
    """Argparse type: an instance 0..255 (0: all)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_INSTANCE:
        raise argparse.ArgumentTypeError(
            f"must be an integer 0..{MAX_INSTANCE} (0: all), got {text!r}")
    return value


def add_parser(sub: Any, add_link_options: Callable[[argparse.ArgumentParser], None]) -> None:
    """``gcs failure COMPONENT TYPE [-i N]`` and the link options."""
    p = sub.add_parser("failure", help="inject a failure (MAV_CMD_INJECT_FAILURE), as PX4's "
                       "failure command; needs SYS_FAILURE_EN 1")
    p.add_argument("component", choices=COMPONENTS, metavar="COMPONENT",
                   help="what fails: " + ", ".join(COMPONENTS))
    p.add_argument("type", choices=TYPES, metavar="TYPE",
                   help="how: " + ", ".join(TYPES) + " (ok clears)")
    p.add_argument("-i", "--instance", type=instance_arg, default=0, metavar="N",
                   help="instance, e.g. the motor (1-based; default 0: all)")
    add_link_options(p)
    p.set_defaults(func=cmd_failure)


def command_params(component: str, failure_type: str, instance: int) -> tuple[float, ...]:
    """MAV_CMD_INJECT_FAILURE param1..3: FAILURE_UNIT, FAILURE_TYPE, instance."""
    return (float(COMPONENTS[component]), float(TYPES[failure_type]), float(instance))


def refusal_text(what: str, result: int, texts: Sequence[str]) -> str:
    """The one-line error of a refused injection: the result, the vehicle's reason, what to do."""
    from autopilot.services.failure_injection import DISABLED_TEXT, ENABLE_PARAM
    from gcs.shell import result_name

    if result == _M.MAV_RESULT_DENIED and any(DISABLED_TEXT in t for t in texts):
        return (f"{what}: failure injection is disabled on the vehicle ({ENABLE_PARAM} 0); "
                f"enable it with `gcs param set {ENABLE_PARAM} 1`")
    reason = next((t for t in reversed(texts) if t.startswith(REASON_PREFIXES)), None)
    why = f"{result_name(result)}: {reason}" if reason else result_name(result)
    if result == _M.MAV_RESULT_TEMPORARILY_REJECTED:
        return f"{what}: not now ({why}); try again"
    return f"{what}: refused ({why})"


async def cmd_failure(args: argparse.Namespace) -> int:
    """``failure COMPONENT TYPE [-i N]``: the result and the vehicle's texts; 0 if ACCEPTED."""
    from gcs.command_tools import send_command
    from gcs.connection import vehicle_link
    from gcs.shell import ToolError

    what = f"FAILURE {args.component} {args.type} -i {args.instance}"
    params = command_params(args.component, args.type, args.instance)
    async with vehicle_link(args) as client:
        result, texts = await send_command(client, what, _M.MAV_CMD_INJECT_FAILURE, params)
    for text in texts:
        print(f"vehicle: {text}")
    if result != _M.MAV_RESULT_ACCEPTED:
        raise ToolError(refusal_text(what, result, texts))
    return 0
