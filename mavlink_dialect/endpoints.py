"""Endpoint strings of the command lines: ``tcp:HOST:PORT``, ``udp:HOST:PORT`` and the like.

(Re-exported by :mod:`mavlink_dialect.links`, where the links that use them live.)
"""

from __future__ import annotations

Address = tuple[str, int]


def parse_endpoint(text: str, *, default_host: str = "127.0.0.1") -> tuple[str, Address]:
    """Split ``tcp:HOST:PORT`` / ``udp:HOST:PORT`` (or ``HOST:PORT``, ``:PORT``, ``PORT``).

    Returns ``(scheme, (host, port))``; raises ValueError with a readable message.  Slashes
    after the scheme are skipped (``udp://HOST:PORT`` too).  As in pymavlink and MAVProxy,
    ``udpin:`` is ``udp:`` (listen at HOST:PORT) and ``udpout:`` (scheme ``"udpout"``)
    means send to HOST:PORT from a port of our own.
    """
    scheme = "udp"
    rest = text.strip()
    for prefix, name in (("tcp:", "tcp"), ("udpin:", "udp"), ("udpout:", "udpout"),
                         ("udp:", "udp")):
        if rest.startswith(prefix):
            scheme, rest = name, rest[len(prefix):]
            break
    rest = rest.lstrip("/")
    host, _, port_text = rest.rpartition(":")
    host = host or default_host
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"bad endpoint {text!r}: expected [tcp:|udp:]HOST:PORT") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"bad endpoint {text!r}: port must be 0..65535")
    return scheme, (host, port)
