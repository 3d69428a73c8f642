"""MAVLink 2 message signing: the key file, our timestamps, and the accept/reject rules.

As the MAVLink specification (guide/message_signing) and PX4 define it:

- A signed frame carries 13 more bytes: the link id, a 48-bit timestamp (10 us units since
  2015-01-01 00:00 UTC) and the first 6 bytes of SHA-256(secret key + frame up to and
  including the link id and timestamp).  Outgoing frames are signed by pymavlink
  (``MAVLink.signing``); this module sets its key, link id and timestamp before each frame.
- Our timestamp is the largest of: the wall clock, the last one we used plus one, the
  newest one accepted from a peer.  It is kept in the key file: written at most every
  :data:`PERSIST_INTERVAL_S` (ahead by :data:`PERSIST_MARGIN_S`, so that a crash between
  two writes cannot make a restart reuse a timestamp) and exactly on exit.
- An incoming frame is accepted when it is signed with our key (checked first) and its
  timestamp is newer than the last one accepted on its stream (link id, system id,
  component id); a stream not seen yet is accepted if its timestamp is at most one
  minute older than ours.  The signature is checked before any timestamp is recorded,
  so a forged frame cannot move a stream's timestamp (pymavlink's own check records the
  timestamp first; it is not used for incoming frames).
- Unsigned frames are accepted only for :data:`UNSIGNED_ALLOWED`, the link-liveness
  messages the specification gives as examples (PX4 accepts RADIO_STATUS only): never a
  command, a parameter, a setpoint, a mode or a disturbance.  HEARTBEAT must be signed.

Key file (text, mode 0600, written atomically)::

    # MAVLink 2 signing key (hex) and last timestamp (10 us since 2015-01-01 UTC)
    key 64 hex digits (the 32-byte secret)
    timestamp 1234567890

A file holding only the 64 hex digits (``openssl rand -hex 32 > FILE``) is read too; a
file without a ``key`` line means "no key yet" (signing off until SETUP_SIGNING sets one).
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import logging
import os
import secrets
import stat
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

log = logging.getLogger("mavlink_dialect.signing")

#: Seconds from the Unix epoch to 2015-01-01 00:00 UTC, the epoch of signing timestamps.
EPOCH_2015_S = 1420070400
#: Signing timestamp ticks per second (10 us units).
TICKS_PER_S = 100_000
#: A new stream is accepted if its timestamp is at most this much older than ours (ticks).
NEW_STREAM_MAX_AGE = 60 * TICKS_PER_S
#: The key file's timestamp is written at most this often (s).
PERSIST_INTERVAL_S = 5.0
#: The timestamp written periodically is ahead of the current one by this much (s).
PERSIST_MARGIN_S = 2 * PERSIST_INTERVAL_S
#: Streams remembered per link; older ones (beyond the one-minute rule) are forgotten first.
MAX_STREAMS = 256
#: Messages accepted unsigned when a key is set (link liveness only): RADIO_STATUS (109).
UNSIGNED_ALLOWED = frozenset({109})
KEY_BYTES = 32
_TIMESTAMP_MAX = (1 << 48) - 1
_HEADER = ("# MAVLink 2 signing key (hex) and last timestamp "
           "(10 us since 2015-01-01 UTC)\n")

#: :meth:`LinkSigning.check` verdicts.
ACCEPT, LIVENESS, DROP = 0, 1, 2


class SigningError(ValueError):
    """A key file that cannot be read or used (one readable line)."""


def now_timestamp() -> int:
    """The wall clock as a signing timestamp (10 us units since 2015-01-01 UTC)."""
    return max(0, int((time.time() - EPOCH_2015_S) * TICKS_PER_S))


def parse_key(text: str) -> bytes:
    """A 32-byte key from 64 hex digits; SigningError otherwise."""
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise SigningError("a signing key is 64 hex digits") from None
    if len(key) != KEY_BYTES:
        raise SigningError(f"a signing key is 64 hex digits, got {2 * len(key)}")
    return key


def passphrase_key(passphrase: str) -> bytes:
    """The key MAVProxy's ``signing setup PASSPHRASE`` uses: SHA-256 of the passphrase."""
    return hashlib.sha256(passphrase.encode()).digest()


class KeyFile:
    """The secret key and the last signing timestamp, kept in a file of mode 0600."""

    def __init__(self, path: Path, key: bytes | None = None, timestamp: int = 0) -> None:
        self.path = path
        self.key = key
        self.timestamp = timestamp
        """The last timestamp used or accepted (ticks)."""
        self.streams: dict[tuple[int, int, int], int] = {}
        """The last timestamp accepted per incoming stream (link id, system, component), for
        every link signing with this key: a frame accepted on one link is a replay on the
        others (the spec's streams are the sender's, whatever link brought them)."""
        self._saved_at = time.monotonic()
        self._saving = False
        self._lock = threading.Lock()
        self._warned = False

    @classmethod
    def load(cls, path: str | Path, *, must_exist: bool = False) -> KeyFile:
        """Read ``path`` (a missing file: no key yet, unless ``must_exist``)."""
        path = Path(path)
        try:
            # O_NONBLOCK: opening a FIFO must not wait for a writer (refused just below).
            fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
            with os.fdopen(fd, "rb") as f:
                if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                    raise SigningError(f"signing key {path}: not a regular file")
                raw = f.read(4097)
        except FileNotFoundError:
            if must_exist:
                raise SigningError(f"signing key {path}: no such file") from None
            return cls(path, None, now_timestamp())
        except OSError as exc:
            raise SigningError(f"signing key {path}: {exc.strerror or exc}") from None
        if len(raw) > 4096:
            raise SigningError(f"signing key {path}: not a key file (too long)")
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            raise SigningError(f"signing key {path}: not a key file (not text)") from None
        key, timestamp = cls._parse(text, path)
        if must_exist and key is None:
            raise SigningError(f"signing key {path}: no key in the file")
        return cls(path, key, max(timestamp, now_timestamp()))

    @staticmethod
    def _parse(text: str, path: Path) -> tuple[bytes | None, int]:
        key: bytes | None = None
        timestamp = 0
        lines = [ln.strip() for ln in text.splitlines()]
        lines = [ln for ln in lines if ln and not ln.startswith("#")]
        try:
            if len(lines) == 1 and " " not in lines[0]:
                return parse_key(lines[0]), 0
            for line in lines:
                name, _, value = line.partition(" ")
                if name == "key":
                    key = parse_key(value)
                elif name == "timestamp" and value.strip().isdigit() and len(value) < 20:
                    timestamp = min(int(value), _TIMESTAMP_MAX)
                else:
                    raise SigningError(f"unexpected line {line[:40]!r}")
        except SigningError as exc:
            raise SigningError(f"signing key {path}: {exc}") from None
        return key, timestamp

    def set_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Use ``key`` from now on (None: signing off) and write the file now (OSError)."""
        old = self.key, self.timestamp
        self.key = key
        self.timestamp = max(self.timestamp, min(initial_timestamp, _TIMESTAMP_MAX))
        try:
            self.save()
        except OSError:
            self.key, self.timestamp = old
            raise

    def next_timestamp(self) -> int:
        """The timestamp of the next frame we sign (also noted as the last used)."""
        ts = max(self.timestamp + 1, now_timestamp())
        self.timestamp = ts
        if time.monotonic() - self._saved_at >= PERSIST_INTERVAL_S:
            self._save_later()
        return ts

    def _content(self, timestamp: int) -> str:
        key = "" if self.key is None else f"key {self.key.hex()}\n"
        return f"{_HEADER}{key}timestamp {timestamp}\n"

    def save(self, margin_s: float = 0.0) -> None:
        """Write the key and the timestamp (plus ``margin_s``) atomically, mode 0600."""
        content = self._content(min(self.timestamp + int(margin_s * TICKS_PER_S),
                                    _TIMESTAMP_MAX))
        self._saved_at = time.monotonic()
        with self._lock:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.")
            try:
                os.fchmod(fd, 0o600)
                os.write(fd, content.encode())
                os.fsync(fd)
                os.close(fd)
                fd = -1
                os.replace(tmp, self.path)
            finally:
                if fd >= 0:
                    os.close(fd)
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)

    def _save_later(self) -> None:
        """Write the file in a worker thread (never on the caller's path)."""
        if self._saving:
            return
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            return
        self._saving = True
        self._saved_at = time.monotonic()
        loop.run_in_executor(None, self._save_quietly)

    def _save_quietly(self) -> None:
        try:
            self.save(PERSIST_MARGIN_S)
            self._warned = False
        except OSError as exc:
            if not self._warned:
                log.warning("signing: cannot write %s: %s (retrying)", self.path,
                            exc.strerror or exc)
                self._warned = True
        finally:
            self._saving = False

    def close(self) -> None:
        """Write the last timestamp (on exit); a failure is logged, not raised."""
        try:
            self.save()
        except OSError as exc:
            log.warning("signing: cannot write %s: %s", self.path, exc.strerror or exc)


class LinkSigning:
    """Signing on one link: the key file, our link id, the incoming streams' timestamps.

    The streams' timestamps are the key file's (:attr:`KeyFile.streams`), shared by every
    link of a process that signs with it.  ``dropped`` counts this link's refused frames by
    reason: ``unsigned``, ``bad_signature``, ``replay`` (an old or repeated timestamp, on
    this link or another), ``streams`` (too many streams).
    """

    def __init__(self, keys: KeyFile, link_id: int = 0) -> None:
        self.keys = keys
        self.link_id = link_id & 0xFF
        self.accepted = 0
        self.liveness = 0
        self.dropped = {"unsigned": 0, "bad_signature": 0, "replay": 0, "streams": 0}

    @property
    def streams(self) -> dict[tuple[int, int, int], int]:
        """The incoming streams' last timestamps (the key file's, shared by its links)."""
        return self.keys.streams

    @property
    def active(self) -> bool:
        """True while a key is set."""
        return self.keys.key is not None

    def encode(self, codec: Any, msg: Any) -> bytes:
        """``msg`` packed and signed by ``codec`` (its sequence number advanced)."""
        sig = codec.signing
        sig.secret_key = self.keys.key
        sig.link_id = self.link_id
        sig.timestamp = self.keys.next_timestamp()
        sig.sign_outgoing = True
        try:
            frame = msg.pack(codec)
        finally:
            sig.sign_outgoing = False
        codec.seq = (codec.seq + 1) % 256
        return frame

    def check(self, msg: Any) -> int:
        """:data:`ACCEPT`, :data:`LIVENESS` (unsigned, allowed) or :data:`DROP` ``msg``."""
        key = self.keys.key
        if key is None:
            return ACCEPT
        buf = msg.get_msgbuf()
        if len(buf) < 25 or buf[0] != 0xFD or not buf[2] & 0x01:
            if msg.get_msgId() in UNSIGNED_ALLOWED:
                self.liveness += 1
                return LIVENESS
            self.dropped["unsigned"] += 1
            return DROP
        if hashlib.sha256(key + bytes(buf[:-6])).digest()[:6] != bytes(buf[-6:]):
            self.dropped["bad_signature"] += 1
            return DROP
        link_id = buf[-13]
        ts = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, buf[5], buf[6])
        last = self.streams.get(stream)
        if last is None:
            ours = max(self.keys.timestamp, now_timestamp())
            if ts + NEW_STREAM_MAX_AGE < ours:
                self.dropped["replay"] += 1
                return DROP
            if len(self.streams) >= MAX_STREAMS and not self._forget(ours):
                self.dropped["streams"] += 1
                return DROP
        elif ts <= last:
            self.dropped["replay"] += 1
            return DROP
        self.streams[stream] = ts
        if ts > self.keys.timestamp:
            self.keys.timestamp = ts
        msg._signed = True  # pymavlink's flag, read by get_signed()
        msg._link_id = link_id
        self.accepted += 1
        return ACCEPT

    def _forget(self, ours: int) -> bool:
        """Forget the streams the one-minute rule covers anyway; True if room was made."""
        old = [s for s, t in self.streams.items() if t + NEW_STREAM_MAX_AGE < ours]
        for s in old:
            del self.streams[s]
        return len(self.streams) < MAX_STREAMS


def link_signing(keys: KeyFile | None, link_id: int) -> LinkSigning | None:
    """The signing of one link with ``keys`` (None without a key file)."""
    return None if keys is None else LinkSigning(keys, link_id)


def station_signing(keys: KeyFile | None) -> LinkSigning | None:
    """A ground station's signing with ``keys`` (None without a key file).

    Its link id is random (1..255): two sessions with one key are two streams, not each
    other's replays.
    """
    return None if keys is None else LinkSigning(keys, 1 + secrets.randbelow(255))
