"""A seeded MAVLink fuzzer: hostile frames for any MAVLink peer of this dialect.

:class:`FrameFuzzer` (``random.Random(seed)``: the same seed gives the same frames) makes,
by :data:`KINDS` with the weights of :data:`WEIGHTS`:

* ``valid``: a MAVLink 2 frame with a correct CRC (the message's CRC extra) for a message
  id of the dialect (every id once per round, in a shuffled order), its fields random with
  extremes mixed in (NaN, +-inf, +-3.4e38, denormals and raw bit patterns for floats; the
  minimum, the maximum, 0 and -1 (all bits set, so "negative" for unsigned fields) for
  integers; text without a terminator, invalid UTF-8, all zeros for char arrays); the
  trailing zeros of the payload cut as MAVLink 2 does, the target system often 0
  (broadcast) or the vehicle's;
* ``truncated``: a valid frame cut short anywhere;
* ``oversized``: a valid CRC over a payload longer than the message's (random bytes after
  it, up to the 255 a header can say);
* ``bad_crc``: a valid frame with its checksum changed;
* ``mavlink1``: a MAVLink 1 frame (valid CRC) of a message with an id below 256;
* ``bad_flags``: a valid CRC with unknown incompatibility flags set (to be dropped);
* ``foreign_signature``: a frame signed (MAVLink 2 signing: SHA-256 of key, frame, link
  id and timestamp) with a key that is not the receiver's, with a random timestamp;
* ``random_bytes``: bytes at random, half of them starting with a frame magic.

:meth:`FrameFuzzer.datagrams` groups frames into datagrams (mostly one frame, sometimes a
few concatenated) and :func:`send_udp` sends them, paced, from a socket of its own.
``python -m mavlink_dialect.fuzz udp:HOST:PORT --count N --seed S --rate HZ`` does that
from the command line.  Only this dialect and the standard library are used.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import random
import re
import socket
import struct
import sys
import time
from collections import Counter
from collections.abc import Collection, Iterator, Sequence
from typing import Any

from mavlink_dialect import mavlink
from mavlink_dialect.frames import IFLAG_SIGNED, MAGIC_V1, MAGIC_V2

#: Frame kinds and their weights (a share of the frames made).
WEIGHTS: dict[str, float] = {
    "valid": 0.50, "truncated": 0.07, "oversized": 0.06, "bad_crc": 0.08, "mavlink1": 0.06,
    "bad_flags": 0.06, "foreign_signature": 0.07, "random_bytes": 0.10,
}
KINDS = tuple(WEIGHTS)
MAX_PAYLOAD = 255
#: Datagrams hold one frame, or (this share of them) 2..MAX_BATCH frames concatenated.
BATCH_SHARE = 0.1
MAX_BATCH = 5

_F32_SPECIAL = (math.nan, math.inf, -math.inf, 0.0, -0.0, 3.4e38, -3.4e38, 1.4e-45, -1.4e-45,
                1.17e-38, 1e30, -1e30, 1e-30)
_F64_SPECIAL = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1.7e308, -1.7e308, 5e-324, 1e300,
                -1e300, 3.4e38, 1e30)
_INT_RANGE = {"b": (-128, 127), "B": (0, 255), "h": (-2**15, 2**15 - 1), "H": (0, 2**16 - 1),
              "i": (-2**31, 2**31 - 1), "I": (0, 2**32 - 1), "q": (-2**63, 2**63 - 1),
              "Q": (0, 2**64 - 1)}
_TOKEN = re.compile(r"(\d*)([a-zA-Z?])")
_NAME_CHARS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789"


class MessageSpec:
    """What building a frame of one message needs: id, CRC extra, wire layout."""

    def __init__(self, cls: Any) -> None:
        self.name: str = cls.msgname
        self.msg_id: int = int(cls.id)
        self.crc_extra: int = int(cls.crc_extra)
        fmt = cls.unpacker.format
        fmt = fmt.decode() if isinstance(fmt, bytes) else fmt
        self.tokens: list[tuple[int, str]] = [
            (int(n) if n else 1, t) for n, t in _TOKEN.findall(fmt.lstrip("<"))]
        self.size: int = cls.unpacker.size
        names = list(cls.ordered_fieldnames)
        # Offsets of target_system (a uint8 early in the wire order), for aiming.
        self.target_offset: int | None = None
        if "target_system" in names:
            offset = 0
            for name, (count, kind) in zip(names, self.tokens, strict=False):
                if name == "target_system":
                    self.target_offset = offset
                    break
                offset += struct.calcsize("<" + (f"{count}{kind}" if count > 1 else kind))


def dialect_specs(exclude: Collection[int] = ()) -> list[MessageSpec]:
    """A :class:`MessageSpec` for every message id of the dialect but ``exclude``, by id."""
    return [MessageSpec(cls) for msg_id, cls in sorted(mavlink.mavlink_map.items())
            if msg_id not in exclude]


def crc16(data: bytes, crc_extra: int) -> int:
    """MAVLink's X.25 checksum of ``data`` followed by the message's CRC extra."""
    crc = mavlink.x25crc(data)
    crc.accumulate(bytes([crc_extra]))
    return int(crc.crc)


def frame_v2(spec: MessageSpec, payload: bytes, *, seq: int = 0, system_id: int = 255,
             component_id: int = 190, incompat: int = 0, compat: int = 0, truncate: bool = True,
             payload_len: int | None = None) -> bytes:
    """A MAVLink 2 frame of ``payload`` with a correct CRC (trailing zeros cut if ``truncate``).

    ``payload_len`` overrides the length byte (the CRC still covers the header as sent).
    """
    if truncate:
        payload = payload.rstrip(b"\0") or b"\0"
    n = len(payload) if payload_len is None else payload_len
    header = struct.pack("<BBBBBBBHB", MAGIC_V2, n & 0xFF, incompat, compat, seq & 0xFF,
                         system_id, component_id, spec.msg_id & 0xFFFF, spec.msg_id >> 16)
    return header + payload + struct.pack("<H", crc16(header[1:] + payload, spec.crc_extra))


def frame_v1(spec: MessageSpec, payload: bytes, *, seq: int = 0, system_id: int = 255,
             component_id: int = 190) -> bytes:
    """A MAVLink 1 frame (message id below 256) with a correct CRC."""
    header = struct.pack("<BBBBBB", MAGIC_V1, len(payload), seq & 0xFF, system_id,
                         component_id, spec.msg_id)
    return header + payload + struct.pack("<H", crc16(header[1:] + payload, spec.crc_extra))


def sign(frame: bytes, key: bytes, timestamp: int, link_id: int = 0) -> bytes:
    """``frame`` (made with the signed incompatibility flag) with its MAVLink 2 signature.

    ``timestamp``: 10 us units since 2015-01-01 (48 bits).
    """
    tail = bytes([link_id]) + (timestamp & (2**48 - 1)).to_bytes(6, "little")
    return frame + tail + hashlib.sha256(key + frame + tail).digest()[:6]


class FrameFuzzer:
    """Seeded generator of hostile MAVLink frames (see the module docstring)."""

    def __init__(self, seed: int, *, system_id: int = 255, component_id: int = 190,
                 target_system: int = 1, exclude: Collection[int] = (),
                 weights: dict[str, float] | None = None) -> None:
        self.rng = random.Random(seed)
        self.system_id = system_id
        self.component_id = component_id
        self.target_system = target_system
        self.specs = dialect_specs(exclude)
        self.v1_specs = [s for s in self.specs if s.msg_id < 256]
        self.weights = dict(WEIGHTS if weights is None else weights)
        self.foreign_key = self.rng.randbytes(32)
        self.seq = 0
        self.made: Counter[str] = Counter()
        self._deck: list[MessageSpec] = []

    # --- field values ----------------------------------------------------------------
    def _float(self, size: int) -> bytes:
        rng = self.rng
        r = rng.random()
        if r < 0.15:
            return rng.randbytes(size)  # any bit pattern: NaN payloads, denormals
        fmt = "<f" if size == 4 else "<d"
        if r < 0.45:
            value = rng.choice(_F32_SPECIAL if size == 4 else _F64_SPECIAL)
        elif r < 0.8:
            value = rng.uniform(-2.0, 2.0)
        else:
            value = rng.uniform(-1.0, 1.0) * 10.0 ** rng.randint(-10, 38 if size == 4 else 300)
        try:
            return struct.pack(fmt, value)
        except OverflowError:  # beyond float32
            return struct.pack(fmt, math.copysign(math.inf, value))

    def _int(self, kind: str) -> bytes:
        rng = self.rng
        lo, hi = _INT_RANGE[kind]
        r = rng.random()
        if r < 0.4:
            value = rng.choice((lo, hi, 0, 1, lo + 1, hi - 1))
        elif r < 0.5:
            value = -1 if lo < 0 else hi  # "-1" for an unsigned field: all bits set
        elif r < 0.75:
            value = rng.randint(0, min(hi, 300))
        else:
            value = rng.randint(lo, hi)
        return struct.pack("<" + kind, value)

    def _text(self, size: int) -> bytes:
        rng = self.rng
        r = rng.random()
        if r < 0.15:
            return bytes(size)
        if r < 0.35:
            return rng.randbytes(size)  # invalid UTF-8, control bytes
        n = size if r < 0.6 else rng.randint(1, size)  # full length: no terminator
        text = "".join(rng.choice(_NAME_CHARS) for _ in range(n)).encode()
        return text + bytes(size - n)

    def payload(self, spec: MessageSpec) -> bytes:
        """Random field values for ``spec``, in wire order (full length, not truncated)."""
        out = bytearray()
        for count, kind in spec.tokens:
            if kind == "s":
                out += self._text(count)
                continue
            for _ in range(count):
                if kind in "fd":
                    out += self._float(4 if kind == "f" else 8)
                elif kind in _INT_RANGE:
                    out += self._int(kind)
                else:  # 'c', '?': one byte
                    out += self.rng.randbytes(1)
        if spec.target_offset is not None and self.rng.random() < 0.5:
            out[spec.target_offset] = self.rng.choice((0, self.target_system))
        return bytes(out)

    # --- frames ----------------------------------------------------------------------
    def next_spec(self) -> MessageSpec:
        """The next message: every id of the dialect once per round, in a shuffled order."""
        if not self._deck:
            self._deck = list(self.specs)
            self.rng.shuffle(self._deck)
        return self._deck.pop()

    def _next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def valid(self, spec: MessageSpec | None = None) -> bytes:
        """A valid-CRC MAVLink 2 frame of ``spec`` (or a message at random)."""
        spec = spec or self.next_spec()
        return frame_v2(spec, self.payload(spec), seq=self._next_seq(),
                        system_id=self.system_id, component_id=self.component_id)

    def frame(self) -> tuple[str, bytes]:
        """One frame: ``(kind, bytes)``, the kind drawn with :attr:`weights`."""
        rng = self.rng
        kind = rng.choices(list(self.weights), weights=list(self.weights.values()))[0]
        self.made[kind] += 1
        spec = self.next_spec()
        ids = {"seq": self._next_seq(), "system_id": self.system_id,
               "component_id": self.component_id}
        if kind == "valid":
            return kind, frame_v2(spec, self.payload(spec), **ids)
        if kind == "truncated":
            whole = frame_v2(spec, self.payload(spec), **ids)
            return kind, whole[:rng.randint(1, len(whole) - 1)]
        if kind == "oversized":
            body = self.payload(spec)
            extra = rng.randbytes(rng.randint(1, max(1, MAX_PAYLOAD - len(body))))
            return kind, frame_v2(spec, (body + extra)[:MAX_PAYLOAD], truncate=False, **ids)
        if kind == "bad_crc":
            whole = bytearray(frame_v2(spec, self.payload(spec), **ids))
            whole[-rng.randint(1, 2)] ^= rng.randint(1, 255)
            return kind, bytes(whole)
        if kind == "mavlink1" and self.v1_specs:
            v1 = rng.choice(self.v1_specs)
            return kind, frame_v1(v1, self.payload(v1), **ids)
        if kind == "bad_flags":
            flags = rng.randint(1, 127) << 1  # bits other than 'signed'
            return kind, frame_v2(spec, self.payload(spec), incompat=flags,
                                  compat=rng.randint(0, 255), **ids)
        if kind == "foreign_signature":
            unsigned = frame_v2(spec, self.payload(spec), incompat=IFLAG_SIGNED, **ids)
            return kind, sign(unsigned, self.foreign_key, rng.randint(0, 2**48 - 1),
                              rng.randint(0, 255))
        n = rng.randint(1, 300)
        data = rng.randbytes(n)
        if rng.random() < 0.5:
            data = bytes([rng.choice((MAGIC_V1, MAGIC_V2))]) + data[1:]
        return "random_bytes", data

    def frames(self, count: int) -> Iterator[tuple[str, bytes]]:
        """``count`` frames."""
        for _ in range(count):
            yield self.frame()

    def datagrams(self, count: int) -> Iterator[tuple[int, bytes]]:
        """``count`` frames grouped into datagrams (mostly one frame each): (frames, bytes)."""
        left = count
        while left > 0:
            n = 1 if self.rng.random() >= BATCH_SHARE else self.rng.randint(2, MAX_BATCH)
            n = min(n, left)
            yield n, b"".join(self.frame()[1] for _ in range(n))
            left -= n


def send_udp(address: tuple[str, int], fuzzer: FrameFuzzer, count: int, *,
             rate_hz: float = 5000.0, deadline_s: float | None = None) -> int:
    """Send ``count`` fuzz frames to ``address``, about ``rate_hz`` frames/s; frames sent.

    From a socket of its own on 127.0.0.1, whose incoming datagrams are discarded.  Stops
    early at ``deadline_s`` (``time.monotonic()``).
    """
    sent = 0
    period = 1.0 / rate_hz
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        start = time.monotonic()
        for n, datagram in fuzzer.datagrams(count):
            try:
                sock.sendto(datagram, address)
            except (BlockingIOError, ConnectionRefusedError):
                pass  # the receiver is slow or gone: the frame is lost, as on a real link
            sent += n
            while True:  # what the peer sends us is dropped
                try:
                    sock.recv(65536)
                except (BlockingIOError, ConnectionRefusedError):
                    break
            now = time.monotonic()
            if deadline_s is not None and now > deadline_s:
                break
            ahead = start + sent * period - now
            if ahead > 0.001:
                time.sleep(ahead)
    return sent


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mavlink_dialect.fuzz udp:HOST:PORT``; returns the exit code."""
    from mavlink_dialect.links import parse_endpoint

    p = argparse.ArgumentParser(prog="python -m mavlink_dialect.fuzz",
                                description="Send seeded fuzz MAVLink frames over UDP.")
    p.add_argument("target", help="where to send, e.g. udp:127.0.0.1:14550")
    p.add_argument("--count", type=int, default=10000, help="frames (default 10000)")
    p.add_argument("--seed", type=int, default=0, help="generator seed (default 0)")
    p.add_argument("--rate", type=float, default=5000.0, help="frames/s (default 5000)")
    args = p.parse_args(argv)
    try:
        scheme, address = parse_endpoint(args.target)
        if scheme != "udp" or not (args.count > 0 and args.rate > 0):
            raise ValueError("the target must be udp:HOST:PORT, --count and --rate > 0")
    except ValueError as exc:
        print(f"fuzz: error: {exc}", file=sys.stderr)
        return 2
    fuzzer = FrameFuzzer(args.seed)
    sent = send_udp(address, fuzzer, args.count, rate_hz=args.rate)
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(fuzzer.made.items()))
    print(f"fuzz: {sent} frames to udp:{address[0]}:{address[1]} ({kinds})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
