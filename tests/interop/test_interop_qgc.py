"""Interoperability with QGroundControl: its connect sequence and the services it uses.

A pymavlink client (the generated bindings of our dialect over a plain UDP socket) plays
QGroundControl against a real simulator and autopilot (``sitl.stack.Stack``, real time):
what ``InitialConnectStateMachine`` asks for on connect (REQUEST_MESSAGE AUTOPILOT_VERSION,
the protocol version, AVAILABLE_MODES, COMPONENT_METADATA / COMPONENT_INFORMATION, the
whole parameter list with missing entries re-requested by index, mission, fence and rally
counts), each answer within 1 s and the COMMAND_ACK before the message asked for; then the
services around it: stream rates per link, commands (COMMAND_LONG and COMMAND_INT, NaN
parameters, target components), TIMESYNC, SET_MODE, MAVLink FTP, parameter refusals and
persistence, arming without an AHRS, the offboard fallback and MAVLink 2 framing.

One stack serves most tests (module fixture); the clients are bound before the autopilot
starts, so the very first frame it sends is seen.  Every process is stopped in a
``finally``, whatever the outcome.
"""

from __future__ import annotations

import json
import math
import re
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from airframe.vehicle import load_vehicle
from mavlink_dialect import mavlink as M
from sitl.processes import free_udp_port
from sitl.stack import StackThread

pytestmark = pytest.mark.timeout(60)

ANSWER_S = 1.0  # every answer QGroundControl waits for must come within this
GCS_SYSTEM, GCS_COMPONENT = 255, 190  # QGroundControl's ids
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
STABILIZED = 7 << 16
OFFBOARD = 6 << 16
HOLD = 4 << 16 | 3 << 24
MSG_AVAILABLE_MODES = 435
MSG_COMPONENT_METADATA = 397
MSG_COMPONENT_INFORMATION = 395
FTP_TERMINATE_SESSION = 1
FTP_LIST_DIRECTORY = 3
FTP_OPEN_FILE_RO = 4
FTP_CREATE_FILE = 6
FTP_BURST_READ = 15
FTP_ACK = 128
FTP_NAK = 129
FTP_ERR_FILE_PROTECTED = 9
FTP_ERR_FILE_NOT_FOUND = 10
LOOP_HZ = 1.0 / load_vehicle(None).control_period_s


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def int_of_wire(x: float) -> int:
    """INT32 parameter carried byte-wise in the float ``param_value``."""
    return struct.unpack("<i", struct.pack("<f", x))[0]


def wire_of_int(i: int) -> float:
    return struct.unpack("<f", struct.pack("<i", i))[0]


# ----------------------------------------------------------------------------- the client
@dataclass(frozen=True)
class Rx:
    """One received message: its position in the client's list and its arrival time."""

    index: int
    t: float
    msg: Any


class Client:
    """A ground station on one local UDP port: every message received is kept, timed.

    Replies go to the address the vehicle sent from (as QGroundControl does); a thread
    reads the socket and parses with our dialect's pymavlink parser.
    """

    def __init__(self, port: int, *, system_id: int = GCS_SYSTEM,
                 component_id: int = GCS_COMPONENT) -> None:
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.1)
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser = M.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.received: list[Rx] = []
        self.datagrams: list[bytes] = []  # the first few, raw
        self.non_v2_frames = 0
        self.bad_data = 0
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._closed:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            now = time.monotonic()
            if self.peer is None:
                self.peer = addr
            if len(self.datagrams) < 8:
                self.datagrams.append(data)
            msgs = self._parser.parse_buffer(data) or []
            with self._cond:
                for m in msgs:
                    if m.get_type() == "BAD_DATA":
                        self.bad_data += 1
                        continue
                    if m.get_msgbuf()[0] != 0xFD:
                        self.non_v2_frames += 1
                    self.received.append(Rx(len(self.received), now, m))
                self._cond.notify_all()

    def close(self) -> None:
        self._closed = True
        self._thread.join(2.0)
        self.sock.close()

    # sending
    def send(self, msg: Any) -> int:
        """Send to the vehicle; returns the mark (index) of what arrives afterwards."""
        assert self.peer is not None, "no vehicle heard yet"
        with self._send_lock:
            mark = self.mark()
            self.sock.sendto(msg.pack(self.mav), self.peer)
        return mark

    def command_long(self, command: int, *params: float, target_system: int = 1,
                     target_component: int = 1) -> int:
        p = [*params, *[0.0] * (7 - len(params))]
        return self.send(M.MAVLink_command_long_message(target_system, target_component,
                                                        command, 0, *p))

    def command_int(self, command: int, p1: float = 0.0, p2: float = 0.0, p3: float = 0.0,
                    p4: float = 0.0, x: int = 0, y: int = 0, z: float = 0.0, *,
                    target_component: int = 1) -> int:
        return self.send(M.MAVLink_command_int_message(1, target_component, 0, command, 0, 0,
                                                       p1, p2, p3, p4, x, y, z))

    # receiving
    def mark(self) -> int:
        with self._cond:
            return len(self.received)

    def wait(self, pred: Callable[[Any], bool], timeout: float = ANSWER_S,
             since: int = 0) -> Rx | None:
        """The first message from ``since`` on that matches, waiting up to ``timeout``."""
        deadline = time.monotonic() + timeout
        i = since
        with self._cond:
            while True:
                while i < len(self.received):
                    rx = self.received[i]
                    i += 1
                    if pred(rx.msg):
                        return rx
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def all(self, pred: Callable[[Any], bool], since: int = 0,
            until: int | None = None) -> list[Rx]:
        with self._cond:
            return [rx for rx in self.received[since:until] if pred(rx.msg)]

    def ack(self, command: int, since: int, timeout: float = ANSWER_S) -> Any:
        """The COMMAND_ACK of ``command`` (asserted to come within ``timeout``)."""
        rx = self.wait(of("COMMAND_ACK", command=command), timeout, since)
        assert rx is not None, f"no COMMAND_ACK for command {command} within {timeout} s"
        return rx

    def count(self, kind: str, t0: float, t1: float) -> int:
        with self._cond:
            return sum(1 for rx in self.received
                       if t0 <= rx.t < t1 and rx.msg.get_type() == kind
                       and rx.msg.get_srcComponent() == 1)


def of(kind: str, **fields: Any) -> Callable[[Any], bool]:
    """Predicate: a message of this type with these field values."""

    def pred(m: Any) -> bool:
        return m.get_type() == kind and all(getattr(m, k) == v for k, v in fields.items())

    return pred


def param(name: str) -> Callable[[Any], bool]:
    return lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name


STATUSTEXT_LEN = 50


def statustexts(client: Client, since: int = 0) -> list[tuple[Rx, str]]:
    """Whole STATUSTEXTs: MAVLink 2 chunks (``id`` != 0) joined in ``chunk_seq`` order.

    As QGroundControl and MAVSDK do, a chunked text ends with a chunk shorter than 50
    characters (PX4 sends texts longer than 50 characters so).
    """
    out: list[tuple[Rx, str]] = []
    chunks: dict[int, dict[int, str]] = {}
    for rx in client.all(of("STATUSTEXT"), since):
        m = rx.msg
        if m.id == 0:
            out.append((rx, m.text))
            continue
        parts = chunks.setdefault(m.id, {})
        parts[m.chunk_seq] = m.text
        if len(m.text) < STATUSTEXT_LEN:
            out.append((rx, "".join(parts[k] for k in sorted(parts))))
            del chunks[m.id]
    return out


def wait_text(client: Client, pattern: str, timeout: float = ANSWER_S,
              since: int = 0) -> tuple[Rx, str] | None:
    """The first whole STATUSTEXT matching ``pattern`` (case-insensitive)."""
    regex = re.compile(pattern, re.IGNORECASE)
    deadline = time.monotonic() + timeout
    while True:
        for rx, text in statustexts(client, since):
            if regex.search(text):
                return rx, text
        if time.monotonic() > deadline:
            return None
        time.sleep(0.02)


# ----------------------------------------------------------------------------- the stack


@dataclass
class Vehicle:
    stack: StackThread
    gcs: Client  # on the GCS link (PX4's 14550 side)
    api: Client  # on the offboard-API link (PX4's 14540 side)


def wait_heartbeat(client: Client, timeout: float = 15.0) -> Rx:
    rx = client.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1,
                     timeout)
    assert rx is not None, f"no HEARTBEAT on port {client.port} within {timeout} s"
    return rx


@pytest.fixture(scope="module")
def vehicle() -> Iterator[Vehicle]:
    gcs_port = free_udp_port()
    gcs = Client(gcs_port)  # bound before the autopilot starts: sees its first frame
    api: Client | None = None
    stack: StackThread | None = None
    try:
        stack = StackThread(gcs_port=gcs_port, lockstep=False)
        api = Client(stack.stack.api_port)
        wait_heartbeat(gcs)
        wait_heartbeat(api)
        yield Vehicle(stack, gcs, api)
    finally:
        if stack is not None:
            stack.close()
        gcs.close()
        if api is not None:
            api.close()


def heartbeat_after(client: Client, since: int, custom_mode: int, timeout: float = 2.5) -> Any:
    rx = client.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                     and m.custom_mode == custom_mode, timeout, since)
    assert rx is not None, f"no HEARTBEAT with custom_mode {custom_mode:#x} within {timeout} s"
    return rx.msg


def request(client: Client, msg_id: int, answer: str, *params: float,
            use_int: bool = False) -> tuple[Rx, Rx]:
    """REQUEST_MESSAGE: the ACK (ACCEPTED) and then the message, each within 1 s."""
    if use_int:
        mark = client.command_int(M.MAV_CMD_REQUEST_MESSAGE, float(msg_id), *params)
    else:
        mark = client.command_long(M.MAV_CMD_REQUEST_MESSAGE, float(msg_id), *params)
    t_sent = time.monotonic()
    ack = client.ack(M.MAV_CMD_REQUEST_MESSAGE, mark)
    assert ack.msg.result == M.MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE {msg_id}: {ack.msg}"
    got = client.wait(of(answer), ANSWER_S, mark)
    assert got is not None, f"{answer} not sent within {ANSWER_S} s of its REQUEST_MESSAGE"
    assert got.t - t_sent <= ANSWER_S
    return ack, got


# ----------------------------------------------------------------------------- framing, heartbeat
def test_mavlink2_from_the_first_frame(vehicle: Vehicle) -> None:
    first = vehicle.gcs.datagrams[0]
    assert first[0] == 0xFD, f"first byte on the GCS link {first[0]:#x}, expected 0xFD"
    frames = M.MAVLink(None).parse_buffer(first) or []
    assert frames and all(m.get_msgbuf()[0] == 0xFD for m in frames)
    for client in (vehicle.gcs, vehicle.api):
        assert client.non_v2_frames == 0
        assert client.bad_data == 0


def test_heartbeat_px4_quadrotor_at_1_hz(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    mark, mark_api = gcs.mark(), vehicle.api.mark()
    time.sleep(4.2)
    beats = gcs.all(lambda m: m.get_type() == "HEARTBEAT", mark)
    assert all(rx.msg.get_srcComponent() == 1 and rx.msg.get_srcSystem() == 1 for rx in beats)
    assert 4 <= len(beats) <= 5, [rx.t for rx in beats]
    gaps = [b.t - a.t for a, b in zip(beats, beats[1:], strict=False)]
    assert all(0.8 <= g <= 1.2 for g in gaps), gaps
    hb = beats[-1].msg
    assert hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & CUSTOM
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == STABILIZED
    assert hb.mavlink_version == 3
    assert vehicle.api.all(of("HEARTBEAT"), mark_api), "no HEARTBEAT on the API link"


# ----------------------------------------------------------------------------- QGC's connect
def test_qgc_initial_connect_sequence(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    gcs.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                         M.MAV_STATE_ACTIVE, 3))

    # 1. REQUEST_MESSAGE AUTOPILOT_VERSION (to MAV_COMP_ID_AUTOPILOT1)
    ack, ver = request(gcs, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
    assert ack.index < ver.index, "AUTOPILOT_VERSION sent before its COMMAND_ACK"
    assert (ack.msg.target_system, ack.msg.target_component) == (GCS_SYSTEM, GCS_COMPONENT)
    caps = ver.msg.capabilities
    for cap in ("MAVLINK2", "PARAM_ENCODE_BYTEWISE", "MISSION_INT", "COMMAND_INT",
                "SET_ATTITUDE_TARGET"):
        assert caps & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{cap}"), f"capability {cap} missing"
    assert ver.msg.flight_sw_version != 0

    # 2. the protocol version: MAV_CMD_REQUEST_PROTOCOL_VERSION and REQUEST_MESSAGE 300
    mark = gcs.command_long(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1.0)
    ack = gcs.ack(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, mark)
    assert ack.msg.result == M.MAV_RESULT_ACCEPTED
    pv = gcs.wait(of("PROTOCOL_VERSION"), ANSWER_S, mark)
    assert pv is not None and ack.index < pv.index
    assert (pv.msg.version, pv.msg.min_version, pv.msg.max_version) == (200, 100, 200)
    ack, pv = request(gcs, M.MAVLINK_MSG_ID_PROTOCOL_VERSION, "PROTOCOL_VERSION")
    assert ack.index < pv.index and pv.msg.max_version == 200

    # 3. StandardModes: REQUEST_MESSAGE AVAILABLE_MODES, mode index 1, then the others by
    # index as QGroundControl's StandardModes asks for them; every mode with its name
    _, first = request(gcs, MSG_AVAILABLE_MODES, "AVAILABLE_MODES", 1.0)
    modes = {first.msg.mode_index: first.msg}
    for index in range(2, first.msg.number_modes + 1):
        _, rx = request(gcs, MSG_AVAILABLE_MODES, "AVAILABLE_MODES", float(index))
        modes[rx.msg.mode_index] = rx.msg
    assert sorted(modes) == list(range(1, first.msg.number_modes + 1))
    named = {m.mode_name or "ALTITUDE_HOLD": m.custom_mode for m in modes.values()}
    assert named == {"Stabilized": STABILIZED, "ALTITUDE_HOLD": 2 << 16, "Offboard": OFFBOARD,
                     "Hold": HOLD}
    _, current = request(gcs, 436, "CURRENT_MODE")
    assert current.msg.custom_mode == STABILIZED
    # 4. component information: COMPONENT_METADATA (and the older COMPONENT_INFORMATION),
    # then the general metadata file over MAVLink FTP: see
    # test_qgc_downloads_the_parameter_metadata_over_ftp
    _, meta = request(gcs, MSG_COMPONENT_METADATA, "COMPONENT_METADATA")
    _, info = request(gcs, MSG_COMPONENT_INFORMATION, "COMPONENT_INFORMATION")
    assert meta.msg.uri == info.msg.general_metadata_uri == "mftp:///general.json"
    assert meta.msg.file_crc == info.msg.general_metadata_file_crc != 0

    # 5. the parameters: PARAM_REQUEST_LIST (to MAV_COMP_ID_ALL, as ParameterManager)
    mark = gcs.send(M.MAVLink_param_request_list_message(1, 0))
    t_sent = time.monotonic()
    first = gcs.wait(of("PARAM_VALUE"), ANSWER_S, mark)
    assert first is not None, "no PARAM_VALUE within 1 s of PARAM_REQUEST_LIST"
    count = first.msg.param_count
    assert count >= 16

    def have() -> set[int]:
        return {rx.msg.param_index for rx in gcs.all(of("PARAM_VALUE"), mark)}

    deadline = t_sent + ANSWER_S
    while len(have()) < count and time.monotonic() < deadline:
        time.sleep(0.02)
    values = gcs.all(of("PARAM_VALUE"), mark)
    assert {rx.msg.param_count for rx in values} == {count}
    assert sorted(rx.msg.param_index for rx in values) == list(range(count)), \
        "PARAM_REQUEST_LIST: every index once, within 1 s"
    assert len({rx.msg.param_id for rx in values}) == count
    # missing ones are re-requested by index (none here: ask for the first and last again)
    missing = set(range(count)) - have()
    for index in sorted(missing) or [0, count - 1]:
        mark2 = gcs.send(M.MAVLink_param_request_read_message(1, 0, b"", index))
        rx = gcs.wait(of("PARAM_VALUE", param_index=index), ANSWER_S, mark2)
        assert rx is not None, f"PARAM_REQUEST_READ index {index}: no answer within 1 s"
        assert rx.msg.param_count == count

    # 6. mission, fence and rally points (MissionManager, GeoFenceManager, RallyPointManager)
    for mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                         M.MAV_MISSION_TYPE_RALLY):
        mark = gcs.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
        rx = gcs.wait(of("MISSION_COUNT"), ANSWER_S, mark)
        assert rx is not None, f"no MISSION_COUNT for mission type {mission_type} within 1 s"
        assert (rx.msg.count, rx.msg.mission_type) == (0, mission_type)
        assert (rx.msg.target_system, rx.msg.target_component) == (GCS_SYSTEM, GCS_COMPONENT)


def test_capabilities_home_and_time_on_request(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    mark = gcs.command_long(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0)
    ack = gcs.ack(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mark)
    assert ack.msg.result == M.MAV_RESULT_ACCEPTED
    ver = gcs.wait(of("AUTOPILOT_VERSION"), ANSWER_S, mark)
    assert ver is not None and ack.index < ver.index

    mark = gcs.command_long(M.MAV_CMD_GET_HOME_POSITION)
    ack = gcs.ack(M.MAV_CMD_GET_HOME_POSITION, mark)
    assert ack.msg.result == M.MAV_RESULT_ACCEPTED
    home = gcs.wait(of("HOME_POSITION"), ANSWER_S, ack.index)
    assert home is not None and home.t - ack.t < 0.1, "HOME_POSITION must follow its ACK"
    assert home.msg.latitude != 0 or home.msg.longitude != 0

    ack, home = request(gcs, M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION")
    ack, st = request(gcs, M.MAVLINK_MSG_ID_SYSTEM_TIME, "SYSTEM_TIME")
    assert ack.index < st.index
    assert abs(st.msg.time_unix_usec / 1e6 - time.time()) < 5.0


# ----------------------------------------------------------------------------- parameters
def test_parameter_types_read_by_name_and_index(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    mark = gcs.send(M.MAVLink_param_request_read_message(1, 1, b"SYS_AUTOSTART", -1))
    rx = gcs.wait(param("SYS_AUTOSTART"), ANSWER_S, mark)
    assert rx is not None
    assert rx.msg.param_type == M.MAV_PARAM_TYPE_INT32
    assert int_of_wire(rx.msg.param_value) == 4001, "INT32 must be encoded byte-wise"

    mark = gcs.send(M.MAVLink_param_request_read_message(1, 1, b"ATT_KAPPA", -1))
    kappa = gcs.wait(param("ATT_KAPPA"), ANSWER_S, mark)
    assert kappa is not None
    assert kappa.msg.param_type == M.MAV_PARAM_TYPE_REAL32
    assert kappa.msg.param_value == f32(0.075)

    mark = gcs.send(M.MAVLink_param_request_read_message(1, 1, b"", kappa.msg.param_index))
    same = gcs.wait(of("PARAM_VALUE", param_index=kappa.msg.param_index), ANSWER_S, mark)
    assert same is not None and same.msg.param_id == "ATT_KAPPA"

    mark = gcs.send(M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
    time.sleep(0.5)
    assert not gcs.all(of("PARAM_VALUE"), mark), "a PARAM_VALUE for an unknown name"


def set_param(client: Client, name: str, wire: float, ptype: int) -> Rx:
    mark = client.send(M.MAVLink_param_set_message(1, 1, name.encode(), wire, ptype))
    rx = client.wait(param(name), ANSWER_S, mark)
    assert rx is not None, f"PARAM_SET {name}: no PARAM_VALUE within 1 s"
    return rx


def test_param_set_is_echoed_to_every_ground_station(vehicle: Vehicle) -> None:
    gcs, api = vehicle.gcs, vehicle.api
    try:
        mark_api = api.mark()
        rx = set_param(gcs, "ATT_KAPPA", 0.07, M.MAV_PARAM_TYPE_REAL32)
        assert rx.msg.param_value == f32(0.07)
        other = api.wait(param("ATT_KAPPA"), ANSWER_S, mark_api)
        assert other is not None and other.msg.param_value == f32(0.07), \
            "the change must reach the other ground station too"
        rx = set_param(gcs, "ATT_SIGN_SEL", wire_of_int(0), M.MAV_PARAM_TYPE_INT32)
        assert rx.msg.param_type == M.MAV_PARAM_TYPE_INT32
        assert int_of_wire(rx.msg.param_value) == 0
    finally:
        set_param(gcs, "ATT_KAPPA", 0.075, M.MAV_PARAM_TYPE_REAL32)
        rx = set_param(gcs, "ATT_SIGN_SEL", wire_of_int(1), M.MAV_PARAM_TYPE_INT32)
    assert int_of_wire(rx.msg.param_value) == 1


@pytest.mark.parametrize(("name", "value", "old", "shows"), [
    ("ATT_KAPPA", 0.2, 0.075, "0.2"),     # kappa > min(gamma_max)/2 = 0.075
    ("ATT_RHO_Y", 0.0, 4.2, "0.0"),       # rho <= 0
    ("ATT_RHO_Z", -1.0, 1.74, "-1"),
    ("ATT_GMAX_Z", 0.1, 0.15, "0.05"),    # min(gamma_max)/2 = 0.05 < kappa
])
def test_theorem1_refusal_echoes_the_old_value_and_says_why(
        vehicle: Vehicle, name: str, value: float, old: float, shows: str) -> None:
    gcs = vehicle.gcs
    mark = gcs.mark()
    rx = set_param(gcs, name, value, M.MAV_PARAM_TYPE_REAL32)
    assert rx.msg.param_value == f32(old), f"{name}: refused set must echo the old value"
    found = wait_text(gcs, f"^{name}", ANSWER_S, mark)
    assert found is not None, f"no STATUSTEXT saying why {name} = {value} was refused"
    why, text = found
    assert why.msg.severity <= M.MAV_SEVERITY_WARNING
    assert "Theorem 1" in text
    mark = gcs.send(M.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
    again = gcs.wait(param(name), ANSWER_S, mark)
    assert again is not None and again.msg.param_value == f32(old)
    # The whole reason, with its numbers (PX4 sends a text longer than 50 characters as
    # STATUSTEXT chunks: id != 0, chunk_seq 0, 1..., the last one shorter than 50).
    assert shows in text, f"reason cut short: {text!r}"


# ----------------------------------------------------------------------------- streams
def test_default_stream_rates_on_the_gcs_link(vehicle: Vehicle) -> None:
    expected_hz = {  # PX4 "normal" mode defaults (autopilot/streams.py)
        "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 15.0,
        "ATTITUDE_QUATERNION": 10.0, "ATTITUDE_TARGET": 2.0, "HOME_POSITION": 0.5,
        "SERVO_OUTPUT_RAW": 1.0, "ACTUATOR_OUTPUT_STATUS": 1.0, "BA_CONTROLLER_STATUS": 10.0,
    }
    t0 = time.monotonic()
    time.sleep(4.0)
    t1 = time.monotonic()
    for kind, hz in expected_hz.items():
        n = vehicle.gcs.count(kind, t0, t1)
        want = min(hz, LOOP_HZ) * (t1 - t0)
        assert math.floor(0.75 * want) - 1 <= n <= math.ceil(1.25 * want) + 1, \
            f"{kind}: {n} in {t1 - t0:.1f} s, expected about {want:.1f}"


def test_set_message_interval_is_per_link(vehicle: Vehicle) -> None:
    gcs, api = vehicle.gcs, vehicle.api
    msg_id = M.MAVLINK_MSG_ID_ATTITUDE_TARGET

    def rates(seconds: float) -> tuple[float, float]:
        t0 = time.monotonic()
        time.sleep(seconds)
        t1 = time.monotonic()
        return (gcs.count("ATTITUDE_TARGET", t0, t1) / (t1 - t0),
                api.count("ATTITUDE_TARGET", t0, t1) / (t1 - t0))

    def interval(client: Client) -> int:
        mark = client.command_long(M.MAV_CMD_GET_MESSAGE_INTERVAL, float(msg_id))
        ack = client.ack(M.MAV_CMD_GET_MESSAGE_INTERVAL, mark)
        assert ack.msg.result == M.MAV_RESULT_ACCEPTED
        rx = client.wait(of("MESSAGE_INTERVAL", message_id=msg_id), ANSWER_S, mark)
        assert rx is not None and ack.index < rx.index
        return rx.msg.interval_us

    assert interval(gcs) == 500_000 and interval(api) == 100_000
    before_gcs, before_api = rates(3.0)
    assert 1.3 <= before_gcs <= 2.7 and 8.0 <= before_api <= 12.0, (before_gcs, before_api)
    try:
        mark = gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 50_000.0)
        assert gcs.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, mark).msg.result == M.MAV_RESULT_ACCEPTED
        time.sleep(0.2)
        after_gcs, after_api = rates(2.0)
        assert 17.0 <= after_gcs <= 23.0, f"GCS link {after_gcs:.1f} Hz after asking for 20 Hz"
        assert 8.0 <= after_api <= 12.0, f"the API link changed too: {after_api:.1f} Hz"
        assert interval(gcs) == 50_000 and interval(api) == 100_000

        mark = gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), -1.0)
        assert gcs.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, mark).msg.result == M.MAV_RESULT_ACCEPTED
        time.sleep(0.2)
        off_gcs, off_api = rates(1.5)
        assert off_gcs == 0.0 and off_api > 6.0, (off_gcs, off_api)
        assert interval(gcs) == -1
    finally:
        mark = gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 0.0)
        assert gcs.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, mark).msg.result == M.MAV_RESULT_ACCEPTED
    assert interval(gcs) == 500_000


@pytest.mark.parametrize(("msg_id", "default_us"), [  # PX4's "normal" link defaults
    (M.MAVLINK_MSG_ID_ATTITUDE, 66_667), (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 100_000),
    (M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 500_000), (M.MAVLINK_MSG_ID_SYS_STATUS, 1_000_000),
    (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1_000_000),
    (M.MAVLINK_MSG_ID_HOME_POSITION, 2_000_000),
    (M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 1_000_000),
    (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 1_000_000),
    (M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS, 100_000),
    (M.MAVLINK_MSG_ID_STATUSTEXT, 50_000),  # PX4: configure_stream("STATUSTEXT", 20.0f)
])
def test_every_telemetry_stream_accepts_set_message_interval(vehicle: Vehicle, msg_id: int,
                                                             default_us: int) -> None:
    gcs = vehicle.gcs

    def get() -> int:
        mark = gcs.command_long(M.MAV_CMD_GET_MESSAGE_INTERVAL, float(msg_id))
        ack = gcs.ack(M.MAV_CMD_GET_MESSAGE_INTERVAL, mark)
        assert ack.msg.result == M.MAV_RESULT_ACCEPTED
        rx = gcs.wait(of("MESSAGE_INTERVAL", message_id=msg_id), ANSWER_S, mark)
        assert rx is not None
        return rx.msg.interval_us

    try:
        mark = gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 250_000.0)
        ack = gcs.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, mark)
        assert ack.msg.result == M.MAV_RESULT_ACCEPTED, \
            f"SET_MESSAGE_INTERVAL {msg_id}: result {ack.msg.result}"
        assert get() == 250_000
    finally:
        mark = gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 0.0)
        gcs.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, mark)
    assert get() == default_us, f"default interval of message {msg_id}"


# ----------------------------------------------------------------------------- commands
def test_unknown_command_is_unsupported(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    for send in (gcs.command_long, gcs.command_int):
        mark = send(M.MAV_CMD_USER_1)
        ack = gcs.ack(M.MAV_CMD_USER_1, mark)
        assert ack.msg.result == M.MAV_RESULT_UNSUPPORTED
        assert (ack.msg.target_system, ack.msg.target_component) == (GCS_SYSTEM, GCS_COMPONENT)


def test_nan_parameters_are_unset(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    nan = math.nan
    request(gcs, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION", *[nan] * 6)
    mark = gcs.command_long(M.MAV_CMD_DO_SET_MODE, float(CUSTOM), 7.0, nan, nan, nan, nan, nan)
    assert gcs.ack(M.MAV_CMD_DO_SET_MODE, mark).msg.result == M.MAV_RESULT_ACCEPTED
    mark = gcs.command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                            float(M.MAVLINK_MSG_ID_SYS_STATUS), 0.0, nan, nan, nan, nan, nan)
    assert gcs.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL, mark).msg.result == M.MAV_RESULT_ACCEPTED
    mark = gcs.command_long(M.MAV_CMD_GET_MESSAGE_INTERVAL,
                            float(M.MAVLINK_MSG_ID_SYS_STATUS), nan, nan, nan, nan, nan, nan)
    assert gcs.ack(M.MAV_CMD_GET_MESSAGE_INTERVAL, mark).msg.result == M.MAV_RESULT_ACCEPTED
    rx = gcs.wait(of("MESSAGE_INTERVAL"), ANSWER_S, mark)
    assert rx is not None and rx.msg.interval_us == 1_000_000
    mark = gcs.command_long(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, nan, nan, nan, nan, nan, nan,
                            nan)
    assert gcs.ack(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, mark).msg.result == \
        M.MAV_RESULT_ACCEPTED


def test_command_int_as_well_as_command_long(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    ack, ver = request(gcs, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION",
                       use_int=True)
    assert ack.index < ver.index
    mark = gcs.command_int(M.MAV_CMD_DO_SET_MODE, float(CUSTOM), 7.0, 0.0)
    assert gcs.ack(M.MAV_CMD_DO_SET_MODE, mark).msg.result == M.MAV_RESULT_ACCEPTED
    mark = gcs.command_int(M.MAV_CMD_GET_HOME_POSITION)
    assert gcs.ack(M.MAV_CMD_GET_HOME_POSITION, mark).msg.result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait(of("HOME_POSITION"), ANSWER_S, mark) is not None


def test_target_component_0_and_1_accepted_others_ignored(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    for component in (0, 1):
        mark = gcs.command_long(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1.0,
                                target_component=component)
        ack = gcs.ack(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, mark)
        assert ack.msg.result == M.MAV_RESULT_ACCEPTED, f"target component {component}"
        assert gcs.wait(of("PROTOCOL_VERSION"), ANSWER_S, mark) is not None
    mark = gcs.command_long(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1.0, target_component=42)
    gcs.command_long(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1.0, target_system=7)
    gcs.command_int(M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1.0, target_component=42)
    gcs.send(M.MAVLink_param_request_read_message(1, 42, b"ATT_KAPPA", -1))
    gcs.send(M.MAVLink_param_request_list_message(7, 0))
    time.sleep(ANSWER_S)
    assert not gcs.all(of("COMMAND_ACK"), mark), "a command for another component was ACKed"
    assert not gcs.all(of("PROTOCOL_VERSION"), mark)
    assert not gcs.all(of("PARAM_VALUE"), mark), "a parameter request for another " \
        "component or system was answered"


def test_timesync_is_answered(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    ts1 = 1_234_567_890_123
    mark = gcs.send(M.MAVLink_timesync_message(0, ts1))
    rx = gcs.wait(of("TIMESYNC", ts1=ts1), ANSWER_S, mark)
    assert rx is not None, "no TIMESYNC answer within 1 s"
    assert rx.msg.tc1 != 0
    # an answer (tc1 != 0) is not answered again
    mark = gcs.send(M.MAVLink_timesync_message(5, 777))
    time.sleep(0.5)
    assert not gcs.all(of("TIMESYNC", ts1=777), mark)


def test_set_mode_message_gets_a_command_ack(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    try:
        for custom_mode in (HOLD, STABILIZED):
            mark = gcs.send(M.MAVLink_set_mode_message(1, CUSTOM, custom_mode))
            ack = gcs.ack(M.MAV_CMD_DO_SET_MODE, mark)
            assert ack.msg.result == M.MAV_RESULT_ACCEPTED
            heartbeat_after(gcs, ack.index, custom_mode)
        time.sleep(0.6)  # no setpoint for longer than COM_OF_LOSS_T
        mark = gcs.send(M.MAVLink_set_mode_message(1, CUSTOM, OFFBOARD))
        ack = gcs.ack(M.MAV_CMD_DO_SET_MODE, mark)
        assert ack.msg.result == M.MAV_RESULT_TEMPORARILY_REJECTED, \
            "OFFBOARD without a setpoint stream: retry later (PX4's answer)"
        found = wait_text(gcs, "offboard", ANSWER_S, mark)
        assert found is not None, "no STATUSTEXT saying why OFFBOARD was refused"
        reason = found[1]
        mark = gcs.send(M.MAVLink_set_mode_message(1, CUSTOM, 3 << 16))  # POSCTL
        ack = gcs.ack(M.MAV_CMD_DO_SET_MODE, mark)
        assert ack.msg.result in (M.MAV_RESULT_DENIED, M.MAV_RESULT_TEMPORARILY_REJECTED)
        mark = gcs.send(M.MAVLink_set_mode_message(2, CUSTOM, HOLD))  # another system
        time.sleep(0.5)
        assert not gcs.all(of("COMMAND_ACK"), mark)
    finally:
        gcs.send(M.MAVLink_set_mode_message(1, CUSTOM, STABILIZED))
    # the whole reason (PX4 sends a text longer than 50 characters in STATUSTEXT chunks)
    assert "SET_ATTITUDE_TARGET streaming" in reason, f"reason cut short: {reason!r}"


def ftp(gcs: Client, seq: int, opcode: int, data: bytes = b"", *, session: int = 0,
        offset: int = 0, size: int | None = None) -> list[bytes]:
    """One MAVLink FTP request as QGroundControl's FTPManager sends it; the answer payloads.

    A burst read collects answers up to the one with ``burst_complete`` (or a NAK).
    """
    payload = bytearray(251)
    struct.pack_into("<HBBBBBBI", payload, 0, seq, session, opcode,
                     len(data) if size is None else size, 0, 0, 0, offset)
    payload[12:12 + len(data)] = data
    mark = gcs.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload)))
    answers: list[bytes] = []
    i = mark
    while True:
        rx = gcs.wait(of("FILE_TRANSFER_PROTOCOL"), ANSWER_S, i)
        assert rx is not None, f"FTP opcode {opcode}: no answer within {ANSWER_S} s"
        assert (rx.msg.target_system, rx.msg.target_component) == (GCS_SYSTEM, GCS_COMPONENT)
        reply = bytes(rx.msg.payload)
        assert reply[5] == opcode, "req_opcode must name the request"
        answers.append(reply)
        i = rx.index + 1
        if opcode != FTP_BURST_READ or reply[3] == FTP_NAK or reply[6]:
            return answers


def download(gcs: Client, path: str, seq: int) -> bytes:
    """Open, burst-read and close ``path`` as QGroundControl does (session 0)."""
    [opened] = ftp(gcs, seq, FTP_OPEN_FILE_RO, path.encode())
    assert opened[3] == FTP_ACK, f"open {path}: NAK {opened[12]}"
    assert int.from_bytes(opened[0:2], "little") == seq + 1
    size = int.from_bytes(opened[12:16], "little")
    session = opened[2]
    content = b""
    seq += 2
    while len(content) < size:
        burst = ftp(gcs, seq, FTP_BURST_READ, session=session, offset=len(content), size=239)
        seq += len(burst) + 1
        for reply in burst:
            assert reply[3] == FTP_ACK, f"read {path}: NAK {reply[12]}"
            offset = int.from_bytes(reply[8:12], "little")
            assert offset == len(content), "burst packets in order, without gaps"
            content += reply[12:12 + reply[4]]
    [closed] = ftp(gcs, seq, FTP_TERMINATE_SESSION, session=session)
    assert closed[3] == FTP_ACK
    assert len(content) == size
    return content


def test_qgc_downloads_the_parameter_metadata_over_ftp(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    _, meta = request(gcs, MSG_COMPONENT_METADATA, "COMPONENT_METADATA")
    assert meta.msg.uri.startswith("mftp://")
    general_bytes = download(gcs, meta.msg.uri.removeprefix("mftp://"), 10)
    assert zlib.crc32(general_bytes) == meta.msg.file_crc
    general = json.loads(general_bytes)
    [param_meta] = [t for t in general["metadataTypes"] if t["type"] == 1]  # PARAMETER
    params_bytes = download(gcs, param_meta["uri"].removeprefix("mftp://"), 100)
    assert zlib.crc32(params_bytes) == param_meta["fileCrc"]
    entries = {p["name"]: p for p in json.loads(params_bytes)["parameters"]}
    kappa = entries["ATT_KAPPA"]
    assert "kappa" in kappa["shortDesc"] and kappa["units"] == "N m"
    assert kappa["min"] == 0.0 and kappa["max"] > 0.0 and kappa["type"] == "Float"
    # every parameter the vehicle lists over PARAM_* is described
    mark = gcs.send(M.MAVLink_param_request_list_message(1, 0))
    first = gcs.wait(of("PARAM_VALUE"), ANSWER_S, mark)
    assert first is not None and first.msg.param_count == len(entries)


def test_mavlink_ftp_answers_what_it_does_not_have_with_a_nak(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    for seq, opcode, path, err in (
            (7, FTP_OPEN_FILE_RO, b"@PARAM/param.pck?withdefaults=1", FTP_ERR_FILE_NOT_FOUND),
            (300, FTP_LIST_DIRECTORY, b"/nowhere", FTP_ERR_FILE_NOT_FOUND),
            (310, FTP_CREATE_FILE, b"/general.json", FTP_ERR_FILE_PROTECTED)):
        [reply] = ftp(gcs, seq, opcode, path)
        assert reply[3] == FTP_NAK, f"FTP opcode {opcode}: reply opcode {reply[3]}, expected NAK"
        assert int.from_bytes(reply[0:2], "little") == seq + 1
        assert reply[4] >= 1 and reply[12] == err, "a NAK carries its error code"
    [listing] = ftp(gcs, 400, FTP_LIST_DIRECTORY, b"/")
    assert listing[3] == FTP_ACK
    names = [e[1:].split(b"\t")[0] for e in listing[12:12 + listing[4]].split(b"\0") if e]
    assert names == [b"general.json", b"parameters.json"]


# ----------------------------------------------------------------------------- offboard
def test_offboard_falls_back_to_stabilized_after_half_a_second(vehicle: Vehicle) -> None:
    gcs = vehicle.gcs
    mark = gcs.send(M.MAVLink_param_request_read_message(1, 1, b"MPC_THR_HOVER", -1))
    hover = gcs.wait(param("MPC_THR_HOVER"), ANSWER_S, mark)
    assert hover is not None
    setpoint = M.MAVLink_set_attitude_target_message(0, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0.0,
                                                     0.0, 0.0, hover.msg.param_value)
    stop = threading.Event()
    last_sent = [0.0]

    def stream() -> None:
        while not stop.is_set():
            gcs.send(setpoint)
            last_sent[0] = time.monotonic()
            time.sleep(0.05)

    streamer = threading.Thread(target=stream, daemon=True)
    streamer.start()
    try:
        time.sleep(0.5)
        mark = gcs.command_long(M.MAV_CMD_DO_SET_MODE, float(CUSTOM), 6.0, 0.0)
        ack = gcs.ack(M.MAV_CMD_DO_SET_MODE, mark)
        assert ack.msg.result == M.MAV_RESULT_ACCEPTED, "OFFBOARD with setpoints streaming"
        hb = heartbeat_after(gcs, ack.index, OFFBOARD)
        assert hb.base_mode & CUSTOM
        time.sleep(0.3)
    finally:
        stop.set()
        streamer.join(2.0)
    t_last = last_sent[0]
    mark = gcs.mark()
    found = wait_text(gcs, r"offboard.*STABILIZED", 3.0, mark)
    assert found is not None, "no STATUSTEXT on the offboard fallback"
    lost = found[0]
    delay = lost.t - t_last
    assert 0.45 <= delay <= 0.7, f"fallback {delay:.3f} s after the last setpoint, expected 0.5"
    heartbeat_after(gcs, lost.index, STABILIZED)


# ----------------------------------------------------------------------------- own processes
def test_parameters_persist_across_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    args = {"lockstep": False, "autopilot_args": ["--params", str(path)]}

    def run(body: Callable[[Client], None]) -> None:
        port = free_udp_port()
        client = Client(port)
        stack: StackThread | None = None
        try:
            stack = StackThread(gcs_port=port, **args)
            wait_heartbeat(client)
            body(client)
        finally:
            if stack is not None:
                stack.close()
            client.close()

    def change(client: Client) -> None:
        rx = set_param(client, "ATT_KAPPA", 0.06, M.MAV_PARAM_TYPE_REAL32)
        assert rx.msg.param_value == f32(0.06)
        rx = set_param(client, "ATT_SIGN_SEL", wire_of_int(0), M.MAV_PARAM_TYPE_INT32)
        assert int_of_wire(rx.msg.param_value) == 0
        rx = set_param(client, "ATT_RHO_X", -2.0, M.MAV_PARAM_TYPE_REAL32)  # refused
        assert rx.msg.param_value == f32(4.2)

    def check(client: Client) -> None:
        for name, want in (("ATT_KAPPA", f32(0.06)), ("ATT_SIGN_SEL", wire_of_int(0)),
                           ("ATT_RHO_X", f32(4.2))):
            mark = client.send(M.MAVLink_param_request_read_message(1, 1, name.encode(), -1))
            rx = client.wait(param(name), ANSWER_S, mark)
            assert rx is not None and rx.msg.param_value == want, f"{name} after the restart"

    run(change)
    saved = json.loads(path.read_text())
    assert saved.get("ATT_KAPPA") == pytest.approx(0.06) and saved.get("ATT_SIGN_SEL") == 0
    assert "ATT_RHO_X" not in saved
    run(check)


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_arming_denied_with_a_reason_before_any_ahrs_sample(tmp_path: Path) -> None:
    gcs_port, api_port = free_udp_port(), free_udp_port()
    client = Client(gcs_port)
    out = (tmp_path / "autopilot.out").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--sim", f"tcp:127.0.0.1:{free_tcp_port()}",
         "--host", "127.0.0.1", "--gcs-port", str(gcs_port), "--gcs-local-port", "0",
         "--api-port", str(api_port), "--api-local-port", "0", "--no-log"],
        stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT)
    try:
        hb = wait_heartbeat(client, 20.0)
        assert client.datagrams[0][0] == 0xFD, "MAVLink 2 from the first frame (no simulator)"
        assert not hb.msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        mark = client.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        ack = client.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, mark)
        assert ack.msg.result == M.MAV_RESULT_TEMPORARILY_REJECTED, \
            f"arming without AHRS data: {ack.msg} (PX4: TEMPORARILY_REJECTED)"
        found = wait_text(client, "arming.*AHRS", ANSWER_S, mark)
        assert found is not None, "no STATUSTEXT with the reason arming was denied"
        assert found[0].msg.severity <= M.MAV_SEVERITY_WARNING
        # forced (21196) from a ground station: PX4 still runs its checks for external
        # commands (arm(reason, cmd.from_external || !forced))
        mark = client.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0)
        ack = client.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, mark)
        assert ack.msg.result == M.MAV_RESULT_TEMPORARILY_REJECTED
        mark = client.command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)
        assert client.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, mark).msg.result == \
            M.MAV_RESULT_ACCEPTED
        later = client.wait(of("HEARTBEAT"), 2.5, ack.index)
        assert later is not None and not later.msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        status = client.wait(of("SYS_STATUS"), 2.5, mark)
        assert status is not None and not status.msg.onboard_control_sensors_health \
            & M.MAV_SYS_STATUS_AHRS
    finally:
        proc.terminate()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
        out.close()
        client.close()

