"""The autopilot's bytes per control step: the shared framing sends what the old path did.

:func:`fly` drives a real :class:`~autopilot.app.Autopilot` (not started) in lockstep with
the simulator's frames of each period (HIL_SENSOR every other period, HIL_STATE_QUATERNION,
ATTITUDE_QUATERNION) and three ground-station links (a GCS asking for what ``gcs fly`` asks
for every loop, an offboard link at its default rates, a second GCS at the defaults), with
a flight log, over 14 s of simulated time (every stream, the 0.5 Hz ones too), and returns
every frame given to each link and every frame of the log.

Two oracles:

- the path before issue 15's per-step work (:func:`reference_send_streams`: each message
  built by pymavlink, encoded by each link in turn, the first frame logged) gives the same
  frames to each link and to the log;
- the SHA-256 of all of them equals the digest recorded with the autopilot as it was before
  the change (``autopilot`` at 38314af with the payloads of helper D).
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import math
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from vehicle_core import KeptLink

import autopilot.app
import autopilot.telemetry_source
from airframe.vehicle import load_vehicle
from autopilot.app import Autopilot, AutopilotConfig
from autopilot.ground_stations import GroundStations
from autopilot.streams import LinkKind, StreamTable
from mavlink_dialect import mavlink as M
from mavlink_dialect.links import encode_frame, make_codec
from mavlink_dialect.signing import KeyFile, LinkSigning

WATCHED = (M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
           M.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS, M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS)
STEPS = 1070  # 14.08 s at 76 Hz
GOLDEN = "ba4b45cfad151910d756b77890df2d5cfcdc4b2840eacacd025581799f85bf18"
"""SHA-256 of :func:`fly` (see :func:`digest`), recorded with the autopilot before the change.

Recorded again when SYS_STATUS gained its pre-arm and barometer bits and VFR_HUD's throttle
became 0 while disarmed: against the previous digest's frames only those two messages
differed (SYS_STATUS 15/71/15 frames of the three links, VFR_HUD one each).  Again when the
test's autopilot was given ``sim_connected`` as a connection sets it (the AHRS, barometer and
pre-arm bits now need it): one SYS_STATUS frame per link differed, the pre-arm bit before
arming.  Again with SYS_STATUS's GEOFENCE health bit: only the SYS_STATUS frames differed."""


def reference_send_streams(ground: GroundStations, now_us: int, build: Callable[[int], Any],
                           step: dict[int, Any] | None = None) -> None:
    """The streams as sent before the shared framing: one ``link.encode`` per frame."""
    built: dict[int, Any] = dict(step) if step is not None else {}
    logged = set(built)
    for g in ground.links:
        for msg_id in g.streams.due_all(now_us):
            if msg_id not in built:
                built[msg_id] = build(msg_id)
            msg = built[msg_id]
            if msg is None:
                continue
            written = False
            for one in msg if isinstance(msg, list) else (msg,):
                frame = g.link.encode(one)
                g.link.send_bytes(frame)
                if msg_id not in logged:
                    ground.flight_log.write(now_us, frame)
                    written = True
            if written:
                logged.add(msg_id)


def _sim_frames(k: int, loop_us: int) -> bytes:
    """The simulator's frames of period ``k`` (a slowly turning attitude)."""
    codec = make_codec(1, 25)
    codec.seq = k % 256
    t = 1_000_000 + k * loop_us
    a = 0.3 * math.sin(k / 40.0)
    q = [math.cos(a / 2), math.sin(a / 2) * 0.6, -math.sin(a / 2) * 0.8, 0.0]
    out = b""
    if k % 2 == 0:
        out += encode_frame(codec, M.MAVLink_hil_sensor_message(
            t, 0, 0, 0, 0, 0, 0, 0, 0, 0, 955.98 - 0.001 * k, 0.0, 498.0, 11.8, 0x1A00, 0))
    out += encode_frame(codec, M.MAVLink_hil_state_quaternion_message(
        t, q, 0.1 * a, -0.2, 0.3, 473977420, 85455940, 498_000 + k, 12, -3, 4, 12, 12, 5, -7,
        -998))
    out += encode_frame(codec, M.MAVLink_attitude_quaternion_message(
        t // 1000, *q, 0.1 * a, -0.2, 0.3, [0, 0, 0, 0]))
    return out


class FixedWall:
    """A wall clock that stands still: SYS_STATUS's load and SYSTEM_TIME's Unix time
    (the only wall-clock fields of the streams) are then the same in every run."""

    @staticmethod
    def perf_counter() -> float:
        return 100.0

    @staticmethod
    def monotonic() -> float:
        return 100.0

    @staticmethod
    def time() -> float:
        return 1.7e9

    @staticmethod
    def time_ns() -> int:
        return 1_700_000_000_000_000_000


@contextlib.contextmanager
def fixed_wall() -> Iterator[None]:
    """The autopilot's wall clock stands still (its modules' ``time``) while in it."""
    modules = (autopilot.app, autopilot.telemetry_source)
    saved = [m.time for m in modules]  # type: ignore[attr-defined]
    try:
        for m in modules:
            m.time = FixedWall  # type: ignore[attr-defined]
        yield
    finally:
        for m, t in zip(modules, saved, strict=True):
            m.time = t  # type: ignore[attr-defined]


def fly(log_dir: Path, *, reference: bool) -> dict[str, list[bytes]]:
    """Every frame of :data:`STEPS` steps, by link name, and the log's (``"log"``)."""
    with fixed_wall():
        return _fly(log_dir, reference=reference)


def _fly(log_dir: Path, *, reference: bool) -> dict[str, list[bytes]]:

    async def run() -> dict[str, list[bytes]]:
        ap = Autopilot(AutopilotConfig(vehicle=load_vehicle(), lockstep=True))
        if reference:
            ap.build_fast = ap.build  # type: ignore[method-assign]
            ground = ap.ground

            def send(now_us: int, build: Callable[[int], Any],
                     step: dict[int, Any] | None = None) -> None:
                reference_send_streams(ground, now_us, build, step)

            ground.send_streams = send  # type: ignore[method-assign]
        loop_us = round(ap.period_s * 1e6)
        links = [KeptLink("gcs"), KeptLink("api"), KeptLink("gcs2")]
        for link, kind in zip(links, (LinkKind.NORMAL, LinkKind.ONBOARD, LinkKind.NORMAL),
                              strict=True):
            ap.ground.add(link, StreamTable(kind, loop_period_us=loop_us))
        for m in WATCHED:
            table = ap.ground.table(links[0])
            assert table is not None
            table.set_rate_hz(m, math.inf)
        sim = KeptLink("sim")
        ap.sim.link = sim  # type: ignore[assignment]
        ap.core.state.sim_connected = True  # as the connection's callback sets it
        ap.flight_log.open(log_dir, 1_000_000)
        parser = make_codec(1, 1)
        for k in range(STEPS):
            if k == 5:
                ap.core.state.armed = True
            for msg in parser.parse_buffer(_sim_frames(k, loop_us)) or ():
                ap.sim.on_message(msg)
            for link in (*links, sim):
                link.flush()
        ap.flight_log.close()
        out = {link.name: link.frames for link in (*links, sim)}
        (path,) = log_dir.glob("*.tlog")
        out["log"] = _log_frames(path.read_bytes())
        return out

    return asyncio.run(run())


def _log_frames(data: bytes) -> list[bytes]:
    """The frames of a ``.tlog`` (8-byte stamps dropped: they hold the wall clock)."""
    out, pos = [], 0
    while pos < len(data):
        pos += 8
        n = 12 + data[pos + 1] + (13 if data[pos + 2] & 1 else 0)
        out.append(data[pos:pos + n])
        pos += n
    return out


def digest(frames: dict[str, list[bytes]]) -> str:
    h = hashlib.sha256()
    for name in sorted(frames):
        h.update(name.encode())
        for f in frames[name]:
            h.update(len(f).to_bytes(2, "little") + f)
    return h.hexdigest()


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, list[bytes]], ...]:
    return (fly(tmp_path_factory.mktemp("new"), reference=False),
            fly(tmp_path_factory.mktemp("old"), reference=True))


def test_each_link_and_the_log_get_the_frames_of_the_old_path(
        flights: tuple[dict[str, list[bytes]], ...]) -> None:
    new, old = flights
    assert set(new) == {"gcs", "api", "gcs2", "sim", "log"}
    for name in new:
        assert len(new[name]) == len(old[name]), name
        assert new[name] == old[name], name
    # the streams were there: every loop on the first GCS, the slow ones too
    ids = {f[7] | f[8] << 8 | f[9] << 16 for f in new["gcs"]}
    assert {*WATCHED, M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_CURRENT_MODE,
            M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT} <= ids
    assert len(new["gcs"]) > 4 * STEPS and len(new["api"]) > STEPS


def test_the_frames_are_those_recorded_before_the_change(
        flights: tuple[dict[str, list[bytes]], ...]) -> None:
    assert digest(flights[0]) == GOLDEN


def _signed_flight(tmp: Path, *, with_signed: bool) -> dict[str, list[bytes]]:
    """200 steps with a plain GCS link and, ``with_signed``, a signed one beside it."""

    async def run() -> dict[str, list[bytes]]:
        ap = Autopilot(AutopilotConfig(vehicle=load_vehicle(), lockstep=True))
        loop_us = round(ap.period_s * 1e6)
        links = [KeptLink("plain")]
        if with_signed:
            signed = KeptLink("signed")
            signed.signing = LinkSigning(KeyFile(tmp / "key", key=bytes(range(32))), 1)
            links.append(signed)
        for link in links:
            ap.ground.add(link, StreamTable(LinkKind.NORMAL, loop_period_us=loop_us))
            table = ap.ground.table(link)
            assert table is not None
            for m in WATCHED:
                table.set_rate_hz(m, math.inf)
        ap.sim.link = KeptLink("sim")  # type: ignore[assignment]
        parser = make_codec(1, 1)
        for k in range(200):
            for msg in parser.parse_buffer(_sim_frames(k, loop_us)) or ():
                ap.sim.on_message(msg)
            for link in links:
                link.flush()
        return {link.name: link.frames for link in links}

    with fixed_wall():
        return asyncio.run(run())


def test_a_signed_link_signs_what_the_plain_links_frame_and_changes_none_of_theirs(
        tmp_path: Path) -> None:
    both = _signed_flight(tmp_path, with_signed=True)
    alone = _signed_flight(tmp_path, with_signed=False)
    assert both["plain"] == alone["plain"]
    plain, signed = both["plain"], both["signed"]
    assert len(signed) == len(plain) > 4 * 200
    reader = make_codec(255, 190)
    reader.signing.secret_key = bytes(range(32))
    reader.signing.sign_outgoing = False
    for p, s in zip(plain, signed, strict=True):
        assert s[2] & 1 and not p[2] & 1  # signed / unsigned
        assert s[10:-15] == p[10:-2]  # the same payload
        (msg,) = reader.parse_buffer(s)
        assert msg._signed and msg.get_msgId() == p[7] | p[8] << 8 | p[9] << 16
