"""MAVLink 2 signing on the Zenoh link: a vehicle with a key signs and checks there too.

In process: a :class:`ZenohLink` with signing between two Zenoh peer sessions (frames out
signed and split on their keys, frames in checked and counted), and the autopilot's own
Zenoh link (link id 2, beside the UDP links' 0 and 1: unsigned PARAM_SET and COMMAND_LONG
change nothing, get no answer and are counted; signed ones work).  With processes: a
signing vehicle on a router, behind ``gcs bridge``: ``gcs arm`` without the key is refused
for want of an ACK, with ``--signing-key`` it arms the vehicle; ``gcs record --zenoh``
records the signed frames intact.  Without a key nothing changes (``test_zenoh.py``).
"""

from __future__ import annotations

import asyncio
import hashlib
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from support import run_module
from test_zenoh import (
    ARMED,
    Proc,
    ZenohGcs,
    free_tcp_port,
    start_router,
    wait_recorded,
    zenoh_vehicle,
)

from mavlink_dialect import mavlink as M
from mavlink_dialect.frames import SIGNATURE_LEN, frame_header, split_frames
from mavlink_dialect.links import encode_frame, make_codec
from mavlink_dialect.signing import KeyFile, LinkSigning
from mavlink_dialect.tlog import read_tlog
from mavlink_dialect.zenoh.keys import command_key
from mavlink_dialect.zenoh.link import ZenohLink
from mavlink_dialect.zenoh.node import ZenohNode
from mavlink_dialect.zenoh.options import ZenohOptions
from sitl.processes import free_udp_port

pytestmark = pytest.mark.timeout(120)

KEY = bytes(range(200, 232))
OTHER = bytes(range(1, 33))
HB = M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)


def signed_with(frame: bytes, key: bytes) -> bool:
    """True for a whole MAVLink 2 frame, signed (flag 0x01, 13 bytes), valid with ``key``."""
    return (len(frame) >= 25 and frame[0] == 0xFD and bool(frame[2] & 0x01)
            and len(frame) == 12 + frame[1] + SIGNATURE_LEN
            and hashlib.sha256(key + frame[:-6]).digest()[:6] == frame[-6:])


def _name(msg: Any) -> str:
    raw = msg.param_id
    return (raw.decode() if isinstance(raw, bytes) else str(raw)).split("\x00", 1)[0]


def key_file(path: Path, key: bytes | None) -> KeyFile:
    keys = KeyFile.load(path)
    if key is not None:
        keys.set_key(key)
    return keys


def signer(path: Path, key: bytes, link_id: int = 7) -> Callable[[Any], bytes]:
    """A ground station's frames of ``msg`` (system 255, component 190), signed."""
    signing, codec = LinkSigning(key_file(path, key), link_id), make_codec(255, 190)
    return lambda msg: signing.encode(codec, msg)


async def until(pred: Callable[[], bool], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred() and time.monotonic() < deadline:
        await asyncio.sleep(0.05)


async def put_until(node: ZenohNode, key: str, frame: bytes | Callable[[], bytes],
                    done: Callable[[], bool], tries: int = 5) -> None:
    """Publish ``frame`` until ``done()``: a sample can be lost on a loaded machine (our
    publishers drop on congestion, and a subscription takes a while to be matched).  A
    callable ``frame`` is called for each try (a signed frame sent again is a replay)."""
    for _ in range(tries):
        node.put(key, frame() if callable(frame) else frame)
        await until(done, 2.0)
        if done():
            return
    raise AssertionError(f"{key}: not taken after {tries} tries")


async def peer_of(port: int, selector: str) -> tuple[ZenohNode, list[tuple[str, bytes]]]:
    """A Zenoh peer session connecting to ``port``, keeping every sample of ``selector``."""
    node = ZenohNode(ZenohOptions(mode="peer", connect=(f"tcp/127.0.0.1:{port}",)))
    seen: list[tuple[str, bytes]] = []
    node.subscribe(selector, lambda k, p: seen.append((k, p)))
    await node.start(wait_s=5)
    return node, seen


# ----------------------------------------------------------------------------- in process
async def test_zenoh_link_signs_its_frames_and_drops_unsigned_ones(tmp_path: Path) -> None:
    port = free_tcp_port()
    got: list[Any] = []
    link = ZenohLink("zenoh", 4, 1, lambda m, lk, a: got.append(m),
                     node=ZenohNode(ZenohOptions(mode="peer",
                                                 listen=(f"tcp/127.0.0.1:{port}",))),
                     prefix="lab", signing=LinkSigning(key_file(tmp_path / "v.key", KEY), 2))
    await link.open(wait_s=5)
    other, seen = await peer_of(port, "lab/4/*/*")
    try:
        await until(lambda: link.connected and other.connected, 5)
        await asyncio.sleep(0.5)  # declarations propagate
        telemetry = {"lab/4/1/HEARTBEAT", "lab/4/1/PARAM_VALUE", "lab/4/1/SYSTEM_TIME"}
        for _ in range(5):  # two signed frames in one buffer, then one alone
            link.send_bytes(link.encode_all([HB, M.MAVLink_system_time_message(1, 2)]))
            link.send(M.MAVLink_param_value_message(b"ATT_KAPPA", 0.075,
                                                    M.MAV_PARAM_TYPE_REAL32, 40, 3))
            await until(lambda: telemetry <= {k for k, _ in seen}, 2.0)
            if telemetry <= {k for k, _ in seen}:
                break
        cmd = M.MAVLink_command_long_message(4, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        good = signer(tmp_path / "gcs.key", KEY)(cmd)
        dropped = link.signing.dropped
        await put_until(other, "lab/4/in", encode_frame(make_codec(255, 190), cmd),
                        lambda: dropped["unsigned"] >= 1)
        await put_until(other, "lab/4/in", signer(tmp_path / "other.key", OTHER)(cmd),
                        lambda: dropped["bad_signature"] >= 1)  # another key
        await put_until(other, "lab/4/in", good, lambda: link.signing.accepted >= 1)
        await put_until(other, "lab/4/in", good, lambda: dropped["replay"] >= 1)  # again
        await put_until(other, "lab/4/in", encode_frame(make_codec(255, 190),
                        M.MAVLink_radio_status_message(200, 190, 100, 80, 50, 0, 0)),
                        lambda: link.signing.liveness >= 1)  # allowed unsigned (as PX4)
        await asyncio.sleep(0.3)  # nothing more comes
    finally:
        await link.close()
        await other.close()
    assert {k for k, _ in seen} == telemetry
    for key, frame in seen:
        assert signed_with(frame, KEY), key
        assert frame[-SIGNATURE_LEN] == 2  # the link's own id
    # (a retried sample whose first copy came late is counted twice: >= on the counters)
    assert {m.get_type() for m in got} == {"COMMAND_LONG", "RADIO_STATUS"}
    [command] = [m for m in got if m.get_type() == "COMMAND_LONG"]  # once: the rest replays
    assert command.get_signed() and bytes(command.get_msgbuf()) == good
    dropped = link.signing.dropped
    assert dropped["unsigned"] >= 1 and dropped["bad_signature"] >= 1
    assert dropped["replay"] >= 1 and dropped["streams"] == 0
    assert link.signing.accepted == 1 and link.signing.liveness >= 1


async def test_autopilot_zenoh_link_is_signed_on_a_link_id_of_its_own(tmp_path: Path) -> None:
    """The autopilot with a key: on Zenoh an unsigned PARAM_SET or COMMAND_LONG has no effect,
    no answer, and is counted; signed ones are answered; everything published is signed."""
    from airframe.vehicle import load_vehicle
    from autopilot.app import Autopilot, AutopilotConfig
    from autopilot.zenoh_link import link_factory

    port = free_tcp_port()
    factory = link_factory(ZenohOptions(mode="peer", listen=(f"tcp/127.0.0.1:{port}",)),
                           prefix="lab")
    ap = Autopilot(AutopilotConfig(vehicle=load_vehicle(), sim=("127.0.0.1", 9),
                                   gcs_local=("127.0.0.1", 0), gcs_remote=None,
                                   api_local=("127.0.0.1", 0), api_remote=None,
                                   signing=key_file(tmp_path / "vehicle.key", KEY),
                                   extra_links=[factory]))
    await ap.start()
    other: ZenohNode | None = None
    try:
        links = ap.gcs_links
        assert isinstance(links[2], ZenohLink)
        assert [lk.signing.link_id for lk in links] == [0, 1, 2]
        zlink = links[2]
        other, seen = await peer_of(port, "lab/1/1/*")
        await until(lambda: zlink.connected and other.connected, 5)
        await asyncio.sleep(0.5)
        kappa = ap.core.params.value("ATT_KAPPA")
        param_set = M.MAVLink_param_set_message(1, 1, b"ATT_KAPPA", 0.07,
                                                M.MAV_PARAM_TYPE_REAL32)
        arm = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                             1, 0, 0, 0, 0, 0, 0)
        plain = make_codec(255, 190)
        dropped = zlink.signing.dropped
        await put_until(other, "lab/1/in", encode_frame(plain, param_set),
                        lambda: dropped["unsigned"] >= 1)
        await put_until(other, "lab/1/in", encode_frame(plain, arm),
                        lambda: dropped["unsigned"] >= 2)
        await asyncio.sleep(1.0)  # an answer would have come by now
        answers = {"lab/1/1/PARAM_VALUE", "lab/1/1/COMMAND_ACK"}
        assert [k for k, _ in seen if k in answers] == []
        assert ap.core.params.value("ATT_KAPPA") == kappa
        assert zlink.signing.dropped["unsigned"] >= 2 and zlink.received == 0

        sign = signer(tmp_path / "gcs.key", KEY)
        for msg, answer in zip([param_set, arm], ["lab/1/1/PARAM_VALUE", "lab/1/1/COMMAND_ACK"],
                               strict=True):
            await put_until(other, "lab/1/in", lambda m=msg: sign(m),  # signed anew each try
                            lambda a=answer: a in {k for k, _ in seen})
        assert ap.core.params.value("ATT_KAPPA") == pytest.approx(0.07, abs=1e-6)
        assert zlink.signing.accepted >= 2 and zlink.received == zlink.signing.accepted
        assert "lab/1/1/HEARTBEAT" in {k for k, _ in seen}
        for key, frame in seen:
            assert signed_with(frame, KEY), key
            assert frame[-SIGNATURE_LEN] == 2
    finally:
        if other is not None:
            await other.close()
        await ap.stop()


# ----------------------------------------------------------------------------- processes
def test_signing_vehicle_on_zenoh_behind_the_bridge(tmp_path: Path) -> None:
    """A signing ground station behind ``gcs bridge`` arms a signing vehicle on Zenoh; one
    without the key gets no ACK; ``gcs record --zenoh --signing-key`` keeps the signed frames
    intact and gets the parameters with a signed request."""
    key_file(tmp_path / "vehicle.key", KEY)
    shutil.copy(tmp_path / "vehicle.key", tmp_path / "gcs.key")  # each keeps its timestamp
    shutil.copy(tmp_path / "vehicle.key", tmp_path / "record.key")
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs = [start_router(port)]
    gcs = None
    try:
        ap = zenoh_vehicle(ep, procs, "--signing-key", str(tmp_path / "vehicle.key"))
        assert ", signing on" in ap.wait_line(r"^autopilot: system 2.*").group(0)
        gcs_port = free_udp_port()
        bridge = Proc("-m", "gcs", "bridge", "--zenoh-connect", ep, "--remote",
                      f"udp:127.0.0.1:{gcs_port}")
        record = Proc("-m", "gcs", "record", "--zenoh", "--zenoh-connect", ep, "--out-dir",
                      str(tmp_path / "rec"), "--signing-key", str(tmp_path / "record.key"))
        procs[1:1] = [bridge, record]
        bridge.wait_line(r"^bridge: zenoh fleet/\*")
        record.wait_line(r"^record: zenoh")
        gcs = ZenohGcs(ep)
        gcs.wait_type(2, "ATTITUDE_QUATERNION", 20)  # the vehicle runs and is heard
        connect = ["--connect", f"udp:127.0.0.1:{gcs_port}", "--system-id", "2"]
        hb = gcs.wait_type(2, "HEARTBEAT", 5, gcs.mark())
        assert not hb.base_mode & ARMED
        for _ in range(3):  # the signed arm, in the recorder's log too (it may lag: again)
            signed = run_module("gcs", "arm", *connect, "--signing-key",
                                str(tmp_path / "gcs.key"), "--timeout", "10")
            assert signed.returncode == 0, signed.stdout + signed.stderr
            if wait_recorded(tmp_path / "rec", 2, M.MAV_CMD_COMPONENT_ARM_DISARM, 2.0,
                             lambda m: signed_with(bytes(m.get_msgbuf()), KEY)):
                break
        gcs.wait_type(2, "HEARTBEAT", 5, gcs.mark(), lambda m: bool(m.base_mode & ARMED))
        # the vehicle hears the bridge (its subscription matched): an unsigned disarm now
        plain = run_module("gcs", "disarm", *connect, "--timeout", "10")
        assert plain.returncode != 0, plain.stdout + plain.stderr
        assert "no COMMAND_ACK" in plain.stderr and "give --signing-key FILE" in plain.stderr
        hb = gcs.wait_type(2, "HEARTBEAT", 5, gcs.mark())
        assert hb.base_mode & ARMED
        assert gcs.bad_keys == []
        frames = [frame for _, _, _, frame in gcs.received]
        assert frames and all(signed_with(f, KEY) and f[-SIGNATURE_LEN] == 2 for f in frames)
    finally:
        if gcs is not None:
            gcs.close()
        codes = [p.stop() for p in procs]
    assert codes[0] == 0, procs[0].text()
    assert all(c == 0 for c in codes[1:3]), (procs[1].text(), procs[2].text())
    (log,) = (tmp_path / "rec").glob("*-sys2.tlog")
    records = list(read_tlog(log))
    vehicle = [bytes(r.msg.get_msgbuf()) for r in records if r.msg.get_srcSystem() == 2]
    assert len(vehicle) > 50 and all(signed_with(f, KEY) for f in vehicle)
    arms = [r.msg for r in records if r.msg.get_type() == "COMMAND_LONG"
            and r.msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM]
    signed = [m.param1 for m in arms if signed_with(bytes(m.get_msgbuf()), KEY)]
    unsigned = [m.param1 for m in arms if not bytes(m.get_msgbuf())[2] & 0x01]
    assert signed and set(signed) == {1.0}  # the arm, signed ...
    assert unsigned and set(unsigned) == {0.0}  # ... the disarm tries, recorded too
    assert all(frame_header(bytes(m.get_msgbuf()))[0] == 255 for m in arms)
    assert list(split_frames(b"".join(vehicle))) == vehicle  # signed frames split whole
    # the recorder's own PARAM_REQUEST_LIST, signed with its --signing-key, was answered
    requests = [r.msg for r in records if r.msg.get_type() == "PARAM_REQUEST_LIST"]
    assert requests and all(signed_with(bytes(m.get_msgbuf()), KEY) for m in requests)
    assert any(r.msg.get_type() == "PARAM_VALUE" for r in records), "no parameters in the log"


def test_fleet_with_a_signing_key(tmp_path: Path) -> None:
    """``sitl fleet --signing-key FILE``: each vehicle signs on Zenoh from a key file of its
    own; an unsigned PARAM_SET is refused, a signed one set."""
    key_file(tmp_path / "fleet.key", KEY)
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    fleet = Proc("-m", "sitl", "fleet", "--count", "2", "--router", "--zenoh-connect", ep,
                 "--no-log", "--signing-key", str(tmp_path / "fleet.key"), cwd=tmp_path)
    gcs = None
    try:
        fleet.wait_line(r"^fleet: 2 vehicles running", 75)
        assert fleet.text().count(", signing on") == 2, fleet.text()
        for sysid in (1, 2):
            own = KeyFile.load(tmp_path / f"fleet-sys{sysid}.key", must_exist=True)
            assert own.key == KEY and (own.path.stat().st_mode & 0o777) == 0o600
        gcs = ZenohGcs(ep)
        for sysid in (1, 2):
            gcs.wait_type(sysid, "ATTITUDE_QUATERNION", 20)
        sign = signer(tmp_path / "gcs.key", KEY)

        def signed_param(sysid: int, msg: Any) -> float:
            for _ in range(5):
                mark = gcs.mark()
                gcs.session.put(command_key("fleet", sysid), sign(msg))
                try:
                    return float(gcs.wait_type(sysid, "PARAM_VALUE", 1.5, mark, lambda m: _name(
                        m) == "COM_OF_LOSS_T").param_value)
                except AssertionError:
                    continue
            raise AssertionError(f"no PARAM_VALUE from {sysid}")

        for sysid in (1, 2):  # signed: set (the vehicles hear us)
            assert signed_param(sysid, M.MAVLink_param_set_message(
                sysid, 1, b"COM_OF_LOSS_T", 0.9, M.MAV_PARAM_TYPE_REAL32)) == pytest.approx(0.9)
        mark = gcs.mark()
        gcs.send(1, M.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.8,
                                                M.MAV_PARAM_TYPE_REAL32))  # unsigned
        with pytest.raises(AssertionError, match="timed out"):  # (0.9: a late earlier echo)
            gcs.wait_type(1, "PARAM_VALUE", 2.0, mark,
                          lambda m: _name(m) == "COM_OF_LOSS_T" and abs(m.param_value - 0.8) < 1e-6)
        assert signed_param(1, M.MAVLink_param_request_read_message(
            1, 1, b"COM_OF_LOSS_T", -1)) == pytest.approx(0.9)  # unchanged
        frames = [(frame_header(f)[0], f) for _, _, _, f in gcs.received]
        assert {s for s, _ in frames} == {1, 2}
        assert all(signed_with(f, KEY) and f[-SIGNATURE_LEN] == 2 for _, f in frames)
    finally:
        if gcs is not None:
            gcs.close()
        code = fleet.stop()
    assert code == 0, fleet.text()
