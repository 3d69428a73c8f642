"""Component metadata as PX4 serves it: a general file and a parameter file, over MAVLink FTP.

The component information service (https://mavlink.io/en/services/component_information.html):
a ground station requests COMPONENT_METADATA (or the older COMPONENT_INFORMATION) with
MAV_CMD_REQUEST_MESSAGE, reads the ``uri`` of the general metadata file (an ``mftp://``
URI: served by this component's MAVLink FTP server, :mod:`autopilot.ftp_server`), and
fetches from it the files it lists.  QGroundControl's parameter editor takes the
descriptions, units and ranges of the parameters from the parameter file.

Files (plain JSON; the service allows xz, which QGroundControl unpacks when the name ends
in ``.xz``; these are small enough to send as they are):

- ``/general.json`` (COMP_METADATA_TYPE_GENERAL 0): ``version``, vendor and model names,
  firmware version, and ``metadataTypes``: the parameter file with its URI and CRC.
- ``/parameters.json`` (COMP_METADATA_TYPE_PARAMETER 1), PX4's parameter schema
  (``parameter.schema.json`` of the MAVLink component metadata schemas): for every
  parameter of the one table (:mod:`autopilot.param_table`) its name, type (``Float`` or
  ``Int32``), default, group, ``shortDesc`` (the table's description), ``longDesc`` (the
  reason of its range), ``units``, ``min``, ``max``, ``decimalPlaces``,
  ``rebootRequired``, and ``readOnly`` (an extension QGroundControl ignores).

The CRCs are zlib's CRC-32 of the file bytes, as MAVLink FTP's CalcFileCRC32 gives them.
"""

from __future__ import annotations

import functools
import json
import zlib
from collections.abc import Iterable

from autopilot.param_table import ParamDef
from mavlink_dialect import mavlink
from mavlink_dialect.params_wire import ParamType

GENERAL_PATH = "/general.json"
PARAMETERS_PATH = "/parameters.json"
COMP_METADATA_TYPE_GENERAL = 0
COMP_METADATA_TYPE_PARAMETER = 1
VENDOR = "bounded-attitude"
MODEL = "quadrotor (Guerrero-Castellanos et al. 2011)"
URI_LEN = 100

GROUPS: dict[str, str] = {
    "ATT": "Attitude control (bounded law)",
    "COM": "Commander",
    "MAV": "MAVLink",
    "MPC": "Multicopter Position Control",
    "RC": "Radio Calibration",
    "SIM": "Simulator",
    "SYS": "System",
}
"""Parameter group of each name prefix (PX4's group names where PX4 has the prefix)."""

_TYPES = {ParamType.REAL32: "Float", ParamType.INT32: "Int32"}


def mftp_uri(path: str) -> str:
    """The ``mftp://`` URI of ``path`` on the component that sends it."""
    return f"mftp://{path}"


def group_of(name: str) -> str:
    """The group of a parameter, from its prefix (``Miscellaneous`` when unknown)."""
    return GROUPS.get(name.split("_", 1)[0], "Miscellaneous")


def _decimals(d: ParamDef) -> int:
    if d.type is not ParamType.REAL32:
        return 0
    for places in range(7):
        if all(v is None or round(float(v), places) == float(v)
               for v in (d.default, d.min, d.max)):
            return max(places, 2)
    return 6


def parameter_entry(d: ParamDef) -> dict[str, object]:
    """One parameter in PX4's parameter metadata schema."""
    entry: dict[str, object] = {
        "name": d.name,
        "type": _TYPES.get(d.type, "Float"),
        "default": d.default,
        "group": group_of(d.name),
        "shortDesc": d.description,
        "longDesc": f"Range: {d.reason}." if d.reason else "",
        "decimalPlaces": _decimals(d),
        "rebootRequired": d.reboot_required,
        "readOnly": d.read_only,
    }
    if d.unit:
        entry["units"] = d.unit
    if d.min is not None:
        entry["min"] = d.min
    if d.max is not None:
        entry["max"] = d.max
    return entry


def parameter_file(definitions: Iterable[ParamDef]) -> bytes:
    """``/parameters.json`` for ``definitions`` (UTF-8 JSON)."""
    doc = {"version": 1, "scope": "Firmware",
           "parameters": [parameter_entry(d) for d in definitions]}
    return json.dumps(doc, indent=1, sort_keys=False).encode()


def general_file(parameters: bytes, *, firmware_version: str) -> bytes:
    """``/general.json``, listing the parameter file with its CRC."""
    doc = {
        "version": 1,
        "vendorName": VENDOR,
        "modelName": MODEL,
        "firmwareVersion": firmware_version,
        "hardwareVersion": "SITL",
        "metadataTypes": [{"type": COMP_METADATA_TYPE_PARAMETER,
                           "uri": mftp_uri(PARAMETERS_PATH),
                           "fileCrc": zlib.crc32(parameters)}],
    }
    return json.dumps(doc, indent=1).encode()


@functools.cache
def metadata_files(definitions: tuple[ParamDef, ...], *,
                   firmware_version: str) -> dict[str, bytes]:
    """The files the FTP server offers: path -> content (made once per table)."""
    params = parameter_file(definitions)
    return {GENERAL_PATH: general_file(params, firmware_version=firmware_version),
            PARAMETERS_PATH: params}


def component_metadata_message(files: dict[str, bytes], time_boot_ms: int) -> object:
    """COMPONENT_METADATA pointing at ``/general.json``."""
    return mavlink.MAVLink_component_metadata_message(
        time_boot_ms, zlib.crc32(files[GENERAL_PATH]), mftp_uri(GENERAL_PATH).encode())


def component_information_message(files: dict[str, bytes], time_boot_ms: int) -> object:
    """COMPONENT_INFORMATION (the older message) pointing at the same file; no peripherals."""
    return mavlink.MAVLink_component_information_message(
        time_boot_ms, zlib.crc32(files[GENERAL_PATH]), mftp_uri(GENERAL_PATH).encode(), 0, b"")
