"""The Zenoh key scheme of MAVLink: ``<prefix>/<sysid>/<compid>/<MESSAGE_NAME>`` and ``.../in``.

A vehicle publishes each frame on the key of its sender and message name; frames for
vehicle ``sysid`` are published on ``<prefix>/<sysid>/in`` (``docs/zenoh.md``).
"""

from __future__ import annotations

from mavlink_dialect import mavlink

DEFAULT_PREFIX = "fleet"
COMMAND_CHUNK = "in"
"""Last chunk of the key that frames for one vehicle are published on."""


def telemetry_key(prefix: str, system_id: int, component_id: int, name: str) -> str:
    """``<prefix>/<sysid>/<compid>/<MESSAGE_NAME>``: where one component publishes a message."""
    return f"{prefix}/{system_id}/{component_id}/{name}"


def command_key(prefix: str, system_id: int) -> str:
    """``<prefix>/<sysid>/in``: where frames for vehicle ``system_id`` are published."""
    return f"{prefix}/{system_id}/{COMMAND_CHUNK}"


def fleet_selector(prefix: str, name: str = "*", *, system_id: int | str = "*",
                   component_id: int | str = "*") -> str:
    """Key expression of a message of every vehicle (or one): ``fleet/*/1/HEARTBEAT``..."""
    return f"{prefix}/{system_id}/{component_id}/{name}"


def parse_key(prefix: str, key: str) -> tuple[int, int | None, str] | None:
    """``(sysid, compid, name)`` of a telemetry key, ``(sysid, None, "in")`` of a command key.

    None for a key that is not of the scheme under ``prefix``.
    """
    if not key.startswith(prefix + "/"):
        return None
    parts = key[len(prefix) + 1:].split("/")
    try:
        if len(parts) == 2 and parts[1] == COMMAND_CHUNK:
            return int(parts[0]), None, COMMAND_CHUNK
        if len(parts) == 3:
            return int(parts[0]), int(parts[1]), parts[2]
    except ValueError:
        return None
    return None


def message_name(msg_id: int) -> str:
    """Name of a message id in our dialect (``UNKNOWN_<id>`` if it has none)."""
    cls = mavlink.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else f"UNKNOWN_{msg_id}"
