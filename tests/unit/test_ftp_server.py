"""The read-only MAVLink FTP server and the component metadata it serves (no sockets)."""

from __future__ import annotations

import json
import struct
import zlib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot import component_metadata as cm
from autopilot.ftp_server import DATA_LEN, MAX_SESSIONS, PAYLOAD_LEN, Err, FtpServer, Op, payload
from autopilot.params import ParamStore
from mavlink_dialect import mavlink

FILES = {"/general.json": b"g" * 10, "/parameters.json": bytes(range(256)) * 3,
         "/sub/inner.txt": b"inner"}


def answer(server: FtpServer, seq: int, opcode: int, data: bytes = b"", *, session: int = 0,
           offset: int = 0, size: int | None = None) -> list[dict[str, object]]:
    raw = bytearray(payload(seq, session, opcode, data, offset=offset))
    if size is not None:
        raw[4] = size
    out = []
    for reply in server.handle(bytes(raw)):
        assert len(reply) == PAYLOAD_LEN
        s, sess, op, n, req, burst, _, off = struct.unpack_from("<HBBBBBBI", reply)
        out.append({"seq": s, "session": sess, "op": op, "size": n, "req": req,
                    "burst_complete": burst, "offset": off, "data": reply[12:12 + n]})
    return out


def test_the_opcodes_and_errors_are_mavlinks() -> None:
    for op in Op:
        name = {"CALC_FILE_CRC32": "CALCFILECRC", "RESET_SESSIONS": "RESETSESSION"}.get(
            op.name, op.name.replace("_", ""))
        assert getattr(mavlink, f"MAV_FTP_OPCODE_{name}") == op, op
    for err in Err:
        assert getattr(mavlink, f"MAV_FTP_ERR_{err.name.replace('_', '')}") == err, err


def test_list_root_gives_files_with_sizes_and_directories() -> None:
    server = FtpServer(FILES)
    [a] = answer(server, 5, Op.LIST_DIRECTORY, b"/")
    assert (a["op"], a["req"], a["seq"]) == (Op.ACK, Op.LIST_DIRECTORY, 6)
    entries = bytes(a["data"]).split(b"\0")[:-1]  # type: ignore[arg-type]
    assert entries == [b"Fgeneral.json\t10", b"Fparameters.json\t768", b"Dsub"]
    [eof] = answer(server, 6, Op.LIST_DIRECTORY, b"/", offset=3)
    assert eof["op"] == Op.NAK and bytes(eof["data"]) == bytes((Err.EOF,))  # type: ignore[arg-type]
    [sub] = answer(server, 7, Op.LIST_DIRECTORY, b"/sub/")
    assert bytes(sub["data"]) == b"Finner.txt\t5\0"  # type: ignore[arg-type]
    [missing] = answer(server, 8, Op.LIST_DIRECTORY, b"/nowhere")
    assert bytes(missing["data"]) == bytes((Err.FILE_NOT_FOUND,))  # type: ignore[arg-type]


def test_open_read_and_burst_read_return_the_file() -> None:
    server = FtpServer(FILES)
    [opened] = answer(server, 1, Op.OPEN_FILE_RO, b"/parameters.json")
    assert opened["op"] == Op.ACK
    assert struct.unpack("<I", opened["data"]) == (768,)  # type: ignore[arg-type]
    session = int(opened["session"])  # type: ignore[call-overload]
    [read] = answer(server, 2, Op.READ_FILE, session=session, offset=700, size=239)
    assert bytes(read["data"]) == FILES["/parameters.json"][700:]  # type: ignore[arg-type]
    burst = answer(server, 3, Op.BURST_READ_FILE, session=session, offset=0, size=DATA_LEN)
    assert b"".join(bytes(b["data"]) for b in burst) == FILES["/parameters.json"]  # type: ignore[arg-type]
    assert [b["burst_complete"] for b in burst] == [0, 0, 0, 1]
    assert [b["seq"] for b in burst] == [4, 5, 6, 7]
    assert [b["offset"] for b in burst] == [0, 239, 478, 717]
    [eof] = answer(server, 9, Op.READ_FILE, session=session, offset=768, size=10)
    assert bytes(eof["data"]) == bytes((Err.EOF,))  # type: ignore[arg-type]
    [done] = answer(server, 10, Op.TERMINATE_SESSION, session=session)
    assert done["op"] == Op.ACK
    [gone] = answer(server, 11, Op.READ_FILE, session=session, size=10)
    assert bytes(gone["data"]) == bytes((Err.INVALID_SESSION,))  # type: ignore[arg-type]


def test_sessions_are_the_requests_and_limited_and_reset() -> None:
    server = FtpServer(FILES)
    for seq in range(MAX_SESSIONS):
        [a] = answer(server, 2 * seq, Op.OPEN_FILE_RO, b"/general.json", session=200 + seq)
        assert (a["op"], a["session"]) == (Op.ACK, 200 + seq)
    [full] = answer(server, 100, Op.OPEN_FILE_RO, b"/general.json", session=7)
    assert bytes(full["data"]) == bytes((Err.NO_SESSIONS_AVAILABLE,))  # type: ignore[arg-type]
    [again] = answer(server, 101, Op.OPEN_FILE_RO, b"/parameters.json", session=200)
    assert struct.unpack("<I", again["data"]) == (768,)  # type: ignore[arg-type]
    assert answer(server, 102, Op.RESET_SESSIONS)[0]["op"] == Op.ACK
    assert answer(server, 104, Op.OPEN_FILE_RO, b"/general.json", session=7)[0]["op"] == Op.ACK


def test_the_tree_is_read_only_and_unknown_opcodes_are_named() -> None:
    server = FtpServer(FILES)
    for seq, op in enumerate((Op.CREATE_FILE, Op.WRITE_FILE, Op.REMOVE_FILE, Op.RENAME,
                              Op.CREATE_DIRECTORY, Op.TRUNCATE_FILE, Op.OPEN_FILE_WO)):
        [a] = answer(server, 2 * seq, op, b"/general.json")
        assert (a["op"], bytes(a["data"])) == (Op.NAK, bytes((Err.FILE_PROTECTED,)))  # type: ignore[arg-type]
    [a] = answer(server, 50, 16, b"/")  # ListDirectoryWithTime: MAVProxy falls back
    assert bytes(a["data"]) == bytes((Err.UNKNOWN_COMMAND,))  # type: ignore[arg-type]
    assert FILES == {"/general.json": b"g" * 10, "/parameters.json": bytes(range(256)) * 3,
                     "/sub/inner.txt": b"inner"}


def test_crc32_and_a_repeated_request_answered_the_same() -> None:
    server = FtpServer(FILES)
    [crc] = answer(server, 1, Op.CALC_FILE_CRC32, b"/parameters.json")
    assert struct.unpack("<I", crc["data"]) == (zlib.crc32(FILES["/parameters.json"]),)  # type: ignore[arg-type]
    first = answer(server, 3, Op.OPEN_FILE_RO, b"/general.json", session=1)
    again = answer(server, 3, Op.OPEN_FILE_RO, b"/general.json", session=1)  # ACK lost
    assert first == again
    burst = answer(server, 4, Op.BURST_READ_FILE, session=1, size=4)
    assert answer(server, 4, Op.BURST_READ_FILE, session=1, size=4) == burst
    assert b"".join(bytes(b["data"]) for b in burst) == FILES["/general.json"]  # type: ignore[arg-type]


@given(st.binary(max_size=PAYLOAD_LEN + 10))
def test_any_payload_gets_an_answer_never_an_exception(raw: bytes) -> None:
    server = FtpServer(FILES)
    for reply in server.handle(raw):
        assert len(reply) == PAYLOAD_LEN and reply[3] in (Op.ACK, Op.NAK)


def test_parameter_metadata_describes_every_parameter() -> None:
    store = ParamStore.for_vehicle(hover_thrust=0.5)
    files = cm.metadata_files(store.definitions, firmware_version="0.1.0")
    general = json.loads(files[cm.GENERAL_PATH])
    [entry] = general["metadataTypes"]
    assert entry["type"] == cm.COMP_METADATA_TYPE_PARAMETER
    assert entry["uri"] == "mftp:///parameters.json"
    assert entry["fileCrc"] == zlib.crc32(files[cm.PARAMETERS_PATH])
    params = {p["name"]: p for p in json.loads(files[cm.PARAMETERS_PATH])["parameters"]}
    assert set(params) == set(store.names)
    kappa = params["ATT_KAPPA"]
    d = store.definition("ATT_KAPPA")
    assert d is not None
    assert kappa["shortDesc"] == d.description and "Theorem 1" in kappa["longDesc"]
    assert (kappa["units"], kappa["min"], kappa["max"]) == (d.unit, d.min, d.max)
    assert kappa["type"] == "Float" and kappa["group"] == "Attitude control (bounded law)"
    assert params["MAV_SYS_ID"]["type"] == "Int32" and params["MAV_SYS_ID"]["rebootRequired"]
    msg = cm.component_metadata_message(files, 1234)
    assert msg.uri == "mftp:///general.json"  # type: ignore[attr-defined]
    assert msg.file_crc == zlib.crc32(files[cm.GENERAL_PATH])  # type: ignore[attr-defined]


@pytest.mark.parametrize("path", ["general.json", "//general.json", "/./general.json"])
def test_paths_are_normalised(path: str) -> None:
    [a] = answer(FtpServer(FILES), 1, Op.OPEN_FILE_RO, path.encode())
    assert a["op"] == Op.ACK


def test_two_clients_on_session_0_read_their_own_files() -> None:
    server = FtpServer(FILES)
    qgc, mavsdk = (255, 190), (245, 190)

    def reply(client: tuple[int, int], seq: int, op: int, data: bytes = b"",
              **fields: int) -> bytes:
        [raw] = server.handle(payload(seq, 0, op, data, **fields), client)
        return raw

    assert reply(qgc, 1, Op.OPEN_FILE_RO, b"/general.json")[3] == Op.ACK
    assert reply(mavsdk, 1, Op.OPEN_FILE_RO, b"/sub/inner.txt")[3] == Op.ACK  # same seq too
    raw = bytearray(payload(3, 0, Op.READ_FILE))
    raw[4] = 100
    [a] = server.handle(bytes(raw), qgc)
    [b] = server.handle(bytes(raw), mavsdk)
    assert a[12:12 + a[4]] == FILES["/general.json"] and b[12:12 + b[4]] == b"inner"
    assert reply(qgc, 5, Op.TERMINATE_SESSION)[3] == Op.ACK
    [still] = server.handle(bytes(bytearray(payload(7, 0, Op.READ_FILE))), mavsdk)
    assert still[3] == Op.ACK  # the other client's session is not closed
