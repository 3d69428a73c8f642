"""MAVLink frames as bytes: their length and header fields, and splitting a buffer of them."""

from __future__ import annotations

from collections.abc import Iterator

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
V1_OVERHEAD = 8  # magic len seq sys comp msgid + crc[2]
V2_OVERHEAD = 12  # magic len incompat compat seq sys comp msgid[3] + crc[2]
SIGNATURE_LEN = 13
MIN_FRAME_LEN = V1_OVERHEAD
IFLAG_SIGNED = 0x01


def frame_length(data: bytes | bytearray | memoryview, pos: int = 0) -> int | None:
    """Length (bytes) of the MAVLink frame starting at ``data[pos]`` from its header.

    None when ``data[pos]`` is not a frame magic or the header is incomplete; the frame
    itself may extend past the end of ``data``.
    """
    if pos + 3 > len(data):
        return None
    magic = data[pos]
    if magic == MAGIC_V2:
        return V2_OVERHEAD + data[pos + 1] + (SIGNATURE_LEN if data[pos + 2] & IFLAG_SIGNED
                                              else 0)
    if magic == MAGIC_V1:
        return V1_OVERHEAD + data[pos + 1]
    return None


def split_frames(data: bytes | bytearray) -> Iterator[bytes]:
    """The complete frames of a buffer of concatenated frames, garbage skipped.

    Frames are delimited by their header's length only (no CRC check): a byte that is
    not a frame magic is skipped, as is an incomplete frame at the end.
    """
    pos, end = 0, len(data)
    while pos < end:
        n = frame_length(data, pos)
        if n is None:
            pos += 1
            continue
        if pos + n > end:
            return
        yield bytes(data[pos:pos + n])
        pos += n


def frame_header(frame: bytes | bytearray | memoryview) -> tuple[int, int, int] | None:
    """``(sysid, compid, msgid)`` of a MAVLink 2 (or 1) frame, None if it is none."""
    if len(frame) >= 10 and frame[0] == MAGIC_V2:
        return frame[5], frame[6], frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == MAGIC_V1:
        return frame[3], frame[4], frame[5]
    return None
