"""Sample MAVLink frames and ``.tlog`` files shared by the tlog tests (unit and integration)."""

from __future__ import annotations

from pathlib import Path

from mavlink_dialect import mavlink
from mavlink_dialect.links import make_codec
from mavlink_dialect.tlog import TlogWriter


def sample_frames(n: int = 30) -> list[bytes]:
    """A mix of common and dialect messages, MAVLink 2, plus one MAVLink 1 frame."""
    codec = make_codec(1, 1)
    frames: list[bytes] = []
    for k in range(n):
        kind = k % 4
        if kind == 0:
            msg = mavlink.MAVLink_heartbeat_message(2, 12, 129, 7 << 16, 4, 3)
        elif kind == 1:
            msg = mavlink.MAVLink_attitude_quaternion_message(
                k * 13, 1.0, 0.01 * k, -0.02, 0.03, 0.1, 0.2, 0.3, [0, 0, 0, 0])
        elif kind == 2:
            msg = mavlink.MAVLink_ba_controller_status_message(
                k, [0.1, -0.2, 0.3], [0.1, -0.2, 0.15], 4, 0, 0.1, 0.5, 0.013, 0.012,
                0.014, 1e-4, 0, k)
        else:
            msg = mavlink.MAVLink_statustext_message(6, f"text {k}".encode())
        frames.append(msg.pack(codec))
    v1 = make_codec(1, 1)
    frames.append(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(
        v1, force_mavlink1=True))
    return frames


def write_log(path: Path, frames: list[bytes], t0: int = 1_700_000_000_000_000) -> list[int]:
    stamps = [t0 + 13_158 * k for k in range(len(frames))]
    with TlogWriter(path) as w:
        for t, f in zip(stamps, frames, strict=True):
            w.write(t, f)
    return stamps
