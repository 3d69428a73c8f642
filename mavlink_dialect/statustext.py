"""STATUSTEXT texts of any length: MAVLink 2 chunks out, whole texts in.

A text of at most 50 bytes is one STATUSTEXT (``id`` 0).  A longer one goes out in chunks
of 50 bytes that share a non-zero ``id`` and count up in ``chunk_seq``, each ending on a
whole character; a text that is an exact multiple of 50 bytes ends with an empty chunk, so
that the receiver knows the last chunk (the one shorter than 50), as the protocol asks.
"""

from __future__ import annotations

from typing import Any

from mavlink_dialect import mavlink
from mavlink_dialect.fields import text_of

STATUSTEXT_CHUNK = 50


def statustext_messages(severity: int, text: str, chunk_id: int = 0) -> list[Any]:
    """STATUSTEXT messages for ``text``: one when it fits in 50 bytes, else MAVLink 2 chunks.

    Chunks share a non-zero ``id`` (``chunk_id``) and count up in ``chunk_seq``; a text
    that is an exact multiple of 50 bytes ends with an empty chunk, as the protocol asks.
    """
    data = text.encode("utf-8", errors="replace")
    if len(data) <= STATUSTEXT_CHUNK:
        return [mavlink.MAVLink_statustext_message(severity, data)]
    parts: list[bytes] = []
    part = b""
    for char in text:  # chunks end on whole characters
        enc = char.encode("utf-8", errors="replace")
        if len(part) + len(enc) > STATUSTEXT_CHUNK:
            parts.append(part)
            part = b""
        part += enc
    parts.append(part)
    if len(parts[-1]) == STATUSTEXT_CHUNK:
        parts.append(b"")
    ident = chunk_id or 1
    return [mavlink.MAVLink_statustext_message(severity, part, ident, seq)
            for seq, part in enumerate(parts)]


class StatusTextAssembler:
    """Whole texts from STATUSTEXTs, joining MAVLink 2 chunks (``id`` != 0, ``chunk_seq``).

    A chunked text ends with a chunk shorter than 50 characters.
    """

    def __init__(self) -> None:
        self._chunks: dict[int, dict[int, str]] = {}

    def add(self, msg: Any) -> tuple[int, str] | None:
        """``(severity, text)`` once a text is complete, else None."""
        text = text_of(msg.text)
        ident = int(getattr(msg, "id", 0) or 0)
        if ident == 0:
            return int(msg.severity), text
        parts = self._chunks.setdefault(ident, {})
        parts[int(getattr(msg, "chunk_seq", 0))] = text
        if len(text) >= STATUSTEXT_CHUNK:
            return None
        del self._chunks[ident]
        return int(msg.severity), "".join(parts[k] for k in sorted(parts))
