"""SETUP_SIGNING (256): provision, change or remove the vehicle's MAVLink 2 signing key.

As PX4 (mavlink_sign_control) and the MAVLink specification: with no key set, a
SETUP_SIGNING addressed to this system sets one; once a key is set, only a SETUP_SIGNING
signed with it reaches this service (the link drops the others,
:mod:`mavlink_dialect.signing`), and it changes the key, or removes it (signing off) when
the key is all zeros.  The key and the timestamp are written to the ``--signing-key``
file at once; a write that fails leaves the key unchanged and says so.  Without
``--signing-key`` there is nowhere to keep a key: the message is refused with a
STATUSTEXT.
"""

from __future__ import annotations

from typing import Any

from autopilot.core import FlightCore
from autopilot.services.effects import Effect, Text
from mavlink_dialect import mavlink
from mavlink_dialect.signing import KEY_BYTES, KeyFile

_M = mavlink


class SigningService:
    """Handles SETUP_SIGNING with the vehicle's key file (None: signing not configured)."""

    def __init__(self, core: FlightCore, keys: KeyFile | None) -> None:
        self.core = core
        self.keys = keys

    def setup_signing(self, msg: Any) -> list[Effect]:
        """Set, change or remove the key; the STATUSTEXT says which (to the sender)."""
        if msg.target_system != self.core.system_id:
            return []
        keys = self.keys
        if keys is None:
            return [Text(_M.MAV_SEVERITY_WARNING, "Signing: not configured "
                         "(start with --signing-key FILE): SETUP_SIGNING ignored", True)]
        if keys.key is not None and not msg.get_signed():  # a link without signing
            return [Text(_M.MAV_SEVERITY_WARNING,
                         "Signing: SETUP_SIGNING must be signed with the current key", True)]
        key = bytes(msg.secret_key)
        if len(key) != KEY_BYTES:
            return [Text(_M.MAV_SEVERITY_WARNING, "Signing: bad key length", True)]
        new = None if not any(key) else key
        try:
            keys.set_key(new, int(msg.initial_timestamp))
        except OSError as exc:
            return [Text(_M.MAV_SEVERITY_CRITICAL, f"Signing: cannot write key file: "
                         f"{exc.strerror or exc}: key unchanged", True)]
        text = "Signing: key removed, signing off" if new is None else \
            "Signing: key set, signing on"
        return [Text(_M.MAV_SEVERITY_NOTICE, text)]
