"""MAVLink 2 signing and peers on real UDP links in process (defects 8 and 9, link level)."""

from __future__ import annotations

import asyncio
import os
import socket
import stat
from pathlib import Path
from typing import Any

import pytest
from support import read_fifo

from mavlink_dialect import mavlink as M
from mavlink_dialect.links import encode_frame, make_codec
from mavlink_dialect.signing import (
    KeyFile,
    LinkSigning,
    SigningError,
    now_timestamp,
)
from mavlink_dialect.udp_link import GARBAGE_BUDGET_BYTES_PER_S, UdpLink

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
HB = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
PARAM_READ = M.MAVLink_param_request_read_message(1, 1, b"ATT_KAPPA", -1)


def _keys(tmp_path: Path, key: bytes | None, name: str = "key") -> KeyFile:
    keys = KeyFile.load(tmp_path / name)
    if key is not None:
        keys.set_key(key)
    return keys


async def _receiver(signing: LinkSigning | None) -> tuple[UdpLink, list[Any]]:
    got: list[Any] = []
    link = UdpLink("rx", 1, 1, lambda m, link, addr: got.append(m), local=("127.0.0.1", 0),
                   signing=signing)
    return await link.open(), got


def _udp_to(link: UdpLink) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.connect(link.local)
    s.settimeout(0.3)
    return s


def _signed(keys: KeyFile, msg: Any, link_id: int = 3, sysid: int = 255) -> bytes:
    return LinkSigning(keys, link_id).encode(make_codec(sysid, 190), msg)


async def _settle() -> None:
    await asyncio.sleep(0.1)


def _silent(s: socket.socket) -> bool:
    try:
        s.recv(65536)
    except TimeoutError:
        return True
    return False


async def test_signed_frames_are_accepted_and_others_dropped_and_counted(
        tmp_path: Path) -> None:
    keys = _keys(tmp_path, KEY)
    signing = LinkSigning(keys)
    link, got = await _receiver(signing)
    try:
        with _udp_to(link) as s:
            good = _signed(_keys(tmp_path, KEY, "gcs"), PARAM_READ)
            assert good[2] & 0x01 and len(good) == len(encode_frame(make_codec(255, 190),
                                                                     PARAM_READ)) + 13
            s.send(encode_frame(make_codec(255, 190), PARAM_READ))  # unsigned
            s.send(_signed(_keys(tmp_path, OTHER, "foreign"), PARAM_READ))  # foreign key
            s.send(good)
            s.send(good)  # replayed
            await _settle()
        assert [m.get_type() for m in got] == ["PARAM_REQUEST_READ"]
        assert got[0].get_signed()
        assert signing.dropped == {"unsigned": 1, "bad_signature": 1, "replay": 1,
                                   "streams": 0}
    finally:
        link.close()


async def test_no_peer_is_registered_by_a_dropped_frame(tmp_path: Path) -> None:
    signing = LinkSigning(_keys(tmp_path, KEY))
    link, got = await _receiver(signing)
    try:
        with _udp_to(link) as s:
            s.send(encode_frame(make_codec(255, 190), HB))  # unsigned HEARTBEAT
            s.send(_signed(_keys(tmp_path, OTHER, "foreign"), HB))
            await _settle()
            assert link.peers() == [] and got == []
            link.send(HB)
            await _settle()
            assert _silent(s)
            s.send(_signed(_keys(tmp_path, KEY, "gcs"), HB))
            await _settle()
            assert link.peers() == [s.getsockname()]
            link.send(HB)
            await _settle()
            frame = s.recv(65536)
            assert frame[2] & 0x01  # our frames are signed
    finally:
        link.close()


async def test_a_forged_frame_cannot_move_a_streams_timestamp(tmp_path: Path) -> None:
    signing = LinkSigning(_keys(tmp_path, KEY))
    link, got = await _receiver(signing)
    try:
        gcs = _keys(tmp_path, KEY, "gcs")
        with _udp_to(link) as s:
            forged = bytearray(_signed(gcs, PARAM_READ))
            forged[-12:-6] = ((1 << 48) - 2).to_bytes(6, "little")  # far future, bad sig
            s.send(bytes(forged))
            s.send(_signed(gcs, PARAM_READ))
            await _settle()
        assert len(got) == 1 and signing.dropped["bad_signature"] == 1
    finally:
        link.close()


async def test_an_old_new_stream_is_refused_and_radio_status_is_liveness_only(
        tmp_path: Path) -> None:
    signing = LinkSigning(_keys(tmp_path, KEY))
    link, got = await _receiver(signing)
    try:
        old = KeyFile(tmp_path / "old", KEY, now_timestamp() - 120 * 100_000)
        old.next_timestamp = lambda: old.timestamp  # type: ignore[method-assign]
        radio = M.MAVLink_radio_status_message(200, 190, 50, 40, 30, 0, 0)
        with _udp_to(link) as s:
            s.send(_signed(old, PARAM_READ))  # two minutes old on a new stream
            s.send(encode_frame(make_codec(3, 68), radio))  # unsigned RADIO_STATUS
            await _settle()
        assert [m.get_type() for m in got] == ["RADIO_STATUS"]
        assert signing.dropped["replay"] == 1 and signing.liveness == 1
        assert link.peers() == []
    finally:
        link.close()


async def test_without_a_key_frames_are_byte_identical(tmp_path: Path) -> None:
    keys = KeyFile.load(tmp_path / "none")  # a key file with no key yet
    plain = UdpLink("a", 1, 1, lambda *a: None, local=("127.0.0.1", 0))
    keyless = UdpLink("b", 1, 1, lambda *a: None, local=("127.0.0.1", 0),
                      signing=LinkSigning(keys))
    assert [plain.encode(HB) for _ in range(3)] == [keyless.encode(HB) for _ in range(3)]
    keys.key = KEY
    assert keyless.encode(HB)[2] & 0x01 and not plain.encode(HB)[2] & 0x01
    keys.key = None
    assert keyless.encode(HB) == plain.encode(HB)


def test_key_file_mode_timestamp_and_restart(tmp_path: Path) -> None:
    path = tmp_path / "k"
    keys = KeyFile.load(path)
    assert keys.key is None and not path.exists()
    keys.set_key(KEY, initial_timestamp=now_timestamp() + 10**8)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    last = keys.next_timestamp()
    keys.close()
    again = KeyFile.load(path, must_exist=True)
    assert again.key == KEY and again.next_timestamp() > last
    again.set_key(None)
    assert KeyFile.load(path).key is None
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    assert KeyFile.load(tmp_path / "hex").key == KEY


@pytest.mark.parametrize("content", [b"key 1234\n", b"\xff" * 10, b"hello\n", b"x" * 9000,
                                     b"key " + b"0" * 64 + b"\ntimestamp -5\n"])
def test_bad_key_files_give_one_clear_error(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad"
    path.write_bytes(content)
    with pytest.raises(SigningError, match="signing key"):
        KeyFile.load(path)
    with pytest.raises(SigningError, match="no such file"):
        KeyFile.load(tmp_path / "missing", must_exist=True)
    with pytest.raises(SigningError, match="signing key"):
        KeyFile.load(tmp_path)  # a directory


def test_a_fifo_key_file_is_refused_without_waiting(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    _, error = read_fifo(fifo, KeyFile.load)
    assert isinstance(error, SigningError) and "not a regular file" in str(error)


# ----------------------------------------------------------------- defect 9: cheap peers
async def test_a_bad_crc_frame_makes_no_peer() -> None:
    link, got = await _receiver(None)
    try:
        with _udp_to(link) as s:
            frame = bytearray(encode_frame(make_codec(255, 190), HB))
            frame[-1] ^= 0xFF
            s.send(bytes(frame))
            s.send(b"\xfd\x09\x00\x00\x00\xff\xbe\x10\x27\x00" + bytes(11))  # unknown id
            await _settle()
            link.send(HB)
            await _settle()
            assert link.peers() == [] and _silent(s)
    finally:
        link.close()


async def test_only_a_heartbeat_makes_a_streaming_peer() -> None:
    link, got = await _receiver(None)
    try:
        with _udp_to(link) as s:
            s.send(encode_frame(make_codec(255, 190), PARAM_READ))
            await _settle()
            assert [m.get_type() for m in got] == ["PARAM_REQUEST_READ"]
            link.send(HB)
            await _settle()
            assert link.peers() == [] and _silent(s)
            s.send(encode_frame(make_codec(255, 190), HB))
            await _settle()
            link.send(HB)
            await _settle()
            assert s.recv(65536)[0] == 0xFD
    finally:
        link.close()


async def test_received_work_is_bounded_per_datagram() -> None:
    link, got = await _receiver(None)
    try:
        with _udp_to(link) as s:
            s.send(os.urandom(60_000))
            s.send(encode_frame(make_codec(255, 190), HB) * 150)
            await _settle()
        assert link.dropped["oversize"] == 1
        assert len(got) == 128 and link.dropped["too_many"] == 150 - 128
    finally:
        link.close()


async def test_a_strangers_garbage_is_parsed_up_to_the_budget_then_dropped() -> None:
    """Non-peers' garbage: GARBAGE_BUDGET_BYTES_PER_S parsed, the rest of the second dropped
    unparsed (the deterministic half of test_link_flood: what bounds the flood's cost)."""
    link, got = await _receiver(None)
    size, count = 4000, 20
    # the one that crosses it is parsed too, and the count is of the bytes the parser
    # reports bad (a frame start kept back may move some to the next datagram): + 2
    parsed_at_most = GARBAGE_BUDGET_BYTES_PER_S // size + 2
    try:
        with _udp_to(link) as stranger, _udp_to(link) as peer:
            for _ in range(count):  # back to back: well within one second
                stranger.send(os.urandom(size))
            await _settle()
            assert link.dropped["throttled"] >= count - parsed_at_most, link.dropped
            assert all(m.get_type().startswith("UNKNOWN") for m in got)  # random bytes
            await asyncio.sleep(1.0)  # the budget is the link's, a second at a time: a new
            # station's HEARTBEAT in the same second would be dropped with the garbage
            peer.send(encode_frame(make_codec(254, 190), HB))  # a peer: its frames all count
            await _settle()
            throttled = link.dropped["throttled"]
            assert [m.get_type() for m in got if m.get_type() == "HEARTBEAT"] == ["HEARTBEAT"]
            for _ in range(count):
                peer.send(os.urandom(size))
            await _settle()
            assert link.dropped["throttled"] == throttled  # a peer's bytes are not budgeted
    finally:
        link.close()


async def test_autopilot_answers_a_stranger_directly_but_streams_only_to_heartbeat_peers(
        ) -> None:
    from airframe.vehicle import load_vehicle
    from autopilot.app import Autopilot, AutopilotConfig

    ap = Autopilot(AutopilotConfig(vehicle=load_vehicle(), sim=("127.0.0.1", 9),
                                   gcs_local=("127.0.0.1", 0), gcs_remote=None,
                                   api_local=("127.0.0.1", 0), api_remote=None))
    await ap.start()
    gcs_link = ap.gcs_links[0]
    loop = asyncio.get_running_loop()

    async def received(s: socket.socket, seconds: float) -> list[Any]:
        parser, out = make_codec(255, 190), []
        s.setblocking(False)
        t_end = loop.time() + seconds
        while loop.time() < t_end:
            try:
                data = await asyncio.wait_for(loop.sock_recv(s, 65536), t_end - loop.time())
            except TimeoutError:
                break
            out += [m for m in parser.parse_buffer(data) or () if m.get_type() != "BAD_DATA"]
        return out

    try:
        with _udp_to(gcs_link) as bad, _udp_to(gcs_link) as asker:
            frame = bytearray(encode_frame(make_codec(255, 190), HB))
            frame[-2] ^= 0xFF
            bad.send(bytes(frame))
            asker.send(encode_frame(make_codec(254, 190), M.MAVLink_param_request_list_message(
                1, 1)))
            got = await received(asker, 2.5)  # the idle HEARTBEAT goes out every 1 s
            kinds = [m.get_type() for m in got]
            assert kinds.count("PARAM_VALUE") == got[0].param_count and set(kinds) == {
                "PARAM_VALUE"}
            assert await received(bad, 0.1) == []
            asker.send(encode_frame(make_codec(254, 190), HB))
            assert "HEARTBEAT" in [m.get_type() for m in await received(asker, 2.5)]
    finally:
        await ap.stop()
