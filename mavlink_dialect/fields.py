"""MAVLink field values as Python values: ``char[]`` fields as text."""

from __future__ import annotations

from typing import Any


def text_of(raw: Any) -> str:
    """A MAVLink ``char[]`` field as text: up to its first NUL, bad UTF-8 replaced.

    pymavlink gives ``str`` for MAVLink 2 and ``bytes`` in some paths; both are taken.
    """
    text = raw.decode(errors="replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.split("\x00", 1)[0]
