r"""A read-only MAVLink FTP server over a small in-memory file tree (pure: bytes in, bytes out).

MAVLink FTP (https://mavlink.io/en/services/ftp.html) carries a 251-byte payload in
FILE_TRANSFER_PROTOCOL::

    0  uint16 seq_number      4  uint8 size            8  uint32 offset
    2  uint8  session         5  uint8 req_opcode      12 uint8 data[239]
    3  uint8  opcode          6  uint8 burst_complete
                              7  uint8 padding

What this server does, as PX4's ``MavlinkFTP`` does for a read-only tree:

- ListDirectory (3): ``data`` the path, ``offset`` the first entry; the ACK lists as many
  entries as fit, ``F<name>\t<size>\0`` for a file and ``D<name>\0`` for a directory; an
  offset past the last entry is NAK EOF.
- OpenFileRO (4): the ACK carries the file size (uint32).  The session is the number the
  request carries (MAVProxy picks its own and expects it back; QGroundControl sends 0 and
  reads the ACK's); opening it again replaces its file.  At most :data:`MAX_SESSIONS` are
  open at once (NAK NoSessionsAvailable).
- ReadFile (5) and BurstReadFile (15): ``size`` bytes from ``offset`` of the session's
  file; a burst answers with ACKs until the end of the file, the last with
  ``burst_complete`` 1; reading at or past the end is NAK EOF.
- CalcFileCRC32 (14): the CRC-32 (zlib's polynomial, as MAVProxy and PX4 compute it).
- TerminateSession (1), ResetSessions (2): ACK.
- Create, write, remove, rename, truncate (6-13): NAK FileProtected (the tree is read-only);
  any other opcode: NAK UnknownCommand.

Every answer's ``seq_number`` is the request's plus one (the packets of a burst count on
from there, as PX4's do).  A request repeated byte for byte (its answer was lost) gets the
same answer again, without doing it twice.  Sessions and that memory are per client (the
requester's system and component ids).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Hashable, Mapping
from enum import IntEnum

PAYLOAD_LEN = 251
HEADER_LEN = 12
DATA_LEN = PAYLOAD_LEN - HEADER_LEN
MAX_SESSIONS = 4
_HEADER = struct.Struct("<HBBBBBBI")


class Op(IntEnum):
    """MAVLink FTP opcodes (``MAV_FTP_OPCODE``)."""

    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class Err(IntEnum):
    """MAVLink FTP error codes (``MAV_FTP_ERR``), the first data byte of a NAK."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


_WRITES = frozenset({Op.CREATE_FILE, Op.WRITE_FILE, Op.REMOVE_FILE, Op.CREATE_DIRECTORY,
                     Op.REMOVE_DIRECTORY, Op.OPEN_FILE_WO, Op.TRUNCATE_FILE, Op.RENAME})


def payload(seq: int, session: int, opcode: int, data: bytes = b"", *, req_opcode: int = 0,
            offset: int = 0, burst_complete: bool = False) -> bytes:
    """A 251-byte FTP payload (``data`` at most 239 bytes)."""
    if len(data) > DATA_LEN:
        raise ValueError(f"FTP data is at most {DATA_LEN} bytes, got {len(data)}")
    head = _HEADER.pack(seq & 0xFFFF, session, opcode, len(data), req_opcode,
                        int(burst_complete), 0, offset)
    return head + data + bytes(DATA_LEN - len(data))


class Request:
    """The fields of one request payload (shorter payloads are zero-padded)."""

    __slots__ = ("seq", "session", "opcode", "size", "offset", "data")

    def __init__(self, raw: bytes) -> None:
        raw = bytes(raw[:PAYLOAD_LEN]).ljust(PAYLOAD_LEN, b"\0")
        self.seq, self.session, self.opcode, self.size, _, _, _, self.offset = \
            _HEADER.unpack_from(raw)
        self.data = raw[HEADER_LEN:HEADER_LEN + min(self.size, DATA_LEN)]

    @property
    def path(self) -> str:
        """``data`` as a path: up to the first NUL, normalised to ``/a/b`` form."""
        return normalise_path(self.data.split(b"\0", 1)[0].decode("utf-8", "replace"))


class FtpServer:
    """Serve ``files`` (absolute path -> content) read-only over MAVLink FTP."""

    def __init__(self, files: Mapping[str, bytes]) -> None:
        self.files = {normalise_path(p): bytes(c) for p, c in files.items()}
        self._sessions: dict[tuple[Hashable, int], str] = {}
        self._last: dict[Hashable, tuple[bytes, list[bytes]]] = {}
        self._client: Hashable = None

    def handle(self, raw: bytes, client: Hashable = None) -> list[bytes]:
        """The answer payloads (one, or several for a burst) to one request payload.

        ``client`` names the requester (its system and component ids): each client has its
        own sessions and its own repeated-request memory, so QGroundControl and MAVSDK,
        which both open session 0, can read at once.
        """
        raw = bytes(raw[:PAYLOAD_LEN]).ljust(PAYLOAD_LEN, b"\0")
        last = self._last.get(client)
        if last is not None and last[0] == raw:  # the same request again: its answer was lost
            return list(last[1])
        self._client = client
        answers = self._answer(Request(raw))
        self._last[client] = (raw, answers)
        return answers

    # ------------------------------------------------------------------------ opcodes
    def _answer(self, req: Request) -> list[bytes]:
        op = req.opcode
        if op == Op.LIST_DIRECTORY:
            return [self._list(req)]
        if op == Op.OPEN_FILE_RO:
            return [self._open(req)]
        if op == Op.READ_FILE:
            return [self._read(req, req.offset, burst=False)]
        if op == Op.BURST_READ_FILE:
            return self._burst(req)
        if op == Op.CALC_FILE_CRC32:
            content = self.files.get(req.path)
            if content is None:
                return [self._nak(req, Err.FILE_NOT_FOUND)]
            return [self._ack(req, struct.pack("<I", zlib.crc32(content)))]
        if op == Op.TERMINATE_SESSION:
            if self._sessions.pop((self._client, req.session), None) is None:
                return [self._nak(req, Err.INVALID_SESSION)]
            return [self._ack(req)]
        if op == Op.RESET_SESSIONS:
            for key in [k for k in self._sessions if k[0] == self._client]:
                del self._sessions[key]
            return [self._ack(req)]
        if op in _WRITES:
            return [self._nak(req, Err.FILE_PROTECTED)]
        return [self._nak(req, Err.UNKNOWN_COMMAND)]

    def _entries(self, directory: str) -> list[bytes] | None:
        """The entries of ``directory`` in name order, None if it is no directory."""
        prefix = directory.rstrip("/") + "/"
        files: dict[str, int] = {}
        dirs: set[str] = set()
        for path, content in self.files.items():
            if not path.startswith(prefix):
                continue
            head, sep, _ = path[len(prefix):].partition("/")
            if sep:
                dirs.add(head)
            else:
                files[head] = len(content)
        if not files and not dirs and directory != "/":
            return None
        entries = {name: b"D" + name.encode() + b"\0" for name in dirs}
        entries.update({name: b"F" + name.encode() + b"\t" + str(size).encode() + b"\0"
                        for name, size in files.items()})
        return [entries[name] for name in sorted(entries)]

    def _list(self, req: Request) -> bytes:
        entries = self._entries(req.path)
        if entries is None:
            return self._nak(req, Err.FILE_NOT_FOUND)
        if req.offset >= len(entries):
            return self._nak(req, Err.EOF)
        data = b""
        for entry in entries[req.offset:]:
            if len(data) + len(entry) > DATA_LEN:
                break
            data += entry
        return self._ack(req, data, offset=req.offset)

    def _open(self, req: Request) -> bytes:
        path = req.path
        if path not in self.files:
            return self._nak(req, Err.FILE_NOT_FOUND)
        key = (self._client, req.session)
        if key not in self._sessions and len(self._sessions) >= MAX_SESSIONS:
            return self._nak(req, Err.NO_SESSIONS_AVAILABLE)
        self._sessions[key] = path
        return self._ack(req, struct.pack("<I", len(self.files[path])))

    def _read(self, req: Request, offset: int, *, burst: bool) -> bytes:
        path = self._sessions.get((self._client, req.session))
        if path is None:
            return self._nak(req, Err.INVALID_SESSION)
        content = self.files[path]
        if offset >= len(content):
            return self._nak(req, Err.EOF)
        size = min(req.size or DATA_LEN, DATA_LEN)
        chunk = content[offset:offset + size]
        return self._ack(req, chunk, offset=offset,
                         burst_complete=burst and offset + size >= len(content))

    def _burst(self, req: Request) -> list[bytes]:
        path = self._sessions.get((self._client, req.session))
        if path is None or req.offset >= len(self.files[path]):
            return [self._read(req, req.offset, burst=True)]
        step = min(req.size or DATA_LEN, DATA_LEN)
        end = len(self.files[path])
        answers = [bytearray(self._read(req, offset, burst=True))
                   for offset in range(req.offset, end, step)]
        for i, answer in enumerate(answers):  # as PX4: each packet of a burst counts on
            answer[0:2] = ((req.seq + 1 + i) & 0xFFFF).to_bytes(2, "little")
        return [bytes(a) for a in answers]

    # ------------------------------------------------------------------------ answers
    @staticmethod
    def _ack(req: Request, data: bytes = b"", *, offset: int = 0,
             burst_complete: bool = False) -> bytes:
        return payload(req.seq + 1, req.session, Op.ACK, data, req_opcode=req.opcode,
                       offset=offset, burst_complete=burst_complete)

    @staticmethod
    def _nak(req: Request, err: Err) -> bytes:
        return payload(req.seq + 1, req.session, Op.NAK, bytes((err,)), req_opcode=req.opcode,
                       offset=req.offset)


def normalise_path(text: str) -> str:
    """``text`` as an absolute path without empty or ``.`` parts: ``//a/./b/`` is ``/a/b``."""
    parts = [p for p in text.strip().split("/") if p not in ("", ".")]
    return "/" + "/".join(parts)
