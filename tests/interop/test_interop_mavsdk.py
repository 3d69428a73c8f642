"""Interoperability with MAVSDK 4.1 (the native binding, ``mavsdk.asyncio``).

MAVSDK connects where PX4's offboard API is, the autopilot's API link (``Stack.api_port``,
``udpin://127.0.0.1:PORT``), against a real simulator and autopilot in real time (MAVSDK
works on the wall clock).  It discovers a PX4 quadrotor, reads and sets parameters (a set
breaking Theorem 1 must fail), arms, flies a 20 degree roll in offboard with
``offboard.set_attitude``, sees it in ``telemetry.attitude_euler`` and
``telemetry.attitude_quaternion``, stops offboard (PX4's Hold) and disarms, while a second,
MAVSDK-free pymavlink ground station on the GCS link keeps receiving HEARTBEAT.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import struct
import threading
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, System, Vehicle
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionError, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync, MissionRawError
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

import mavlink_dialect
from airframe.vehicle import load_vehicle
from autopilot.params import ParamStore
from sitl.processes import free_udp_port
from sitl.stack import StackThread

# MAVSDK's C++ library in a child pytest (tests/own_process.py): a crash in it (one SIGABRT
# in mavsdk_destroy killed a whole CI run) fails this test with its output, not the suite.
# Each test is its own session there: the module-scoped stack starts once per test.
pytestmark = [pytest.mark.timeout(60), pytest.mark.own_process]

ROLL_DEG = 20.0
TOLERANCE_DEG = 2.0
SAFETY_ARMED = 128
OFFBOARD = 6 << 16
HOLD = 4 << 16 | 3 << 24


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]




@dataclass
class HeartbeatWatcher:
    """A plain pymavlink ground station (mavutil, our dialect) on the GCS link."""

    port: int
    beats: list[tuple[float, int, int]] = field(default_factory=list)  # t, base, custom

    def __post_init__(self) -> None:
        mavlink_dialect.install_as_pymavlink_dialect()
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}",
                                               dialect=mavlink_dialect.DIALECT_NAME,
                                               source_system=250)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcComponent() == 1:
                with self._lock:
                    self.beats.append((time.monotonic(), msg.base_mode, msg.custom_mode))

    def since(self, t0: float) -> list[tuple[float, int, int]]:
        with self._lock:
            return [b for b in self.beats if b[0] >= t0]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.conn.close()


@dataclass
class Rig:
    stack: StackThread
    watcher: HeartbeatWatcher


@pytest.fixture(scope="module")
def rig() -> Iterator[Rig]:
    gcs_port = free_udp_port()
    watcher = HeartbeatWatcher(gcs_port)
    stack: StackThread | None = None
    try:
        # 300 m up: the released vehicle never reaches the ground during the test.
        stack = StackThread(gcs_port=gcs_port, lockstep=False,
                            sim_args=["--altitude-m", "300"])
        yield Rig(stack, watcher)
    finally:
        if stack is not None:
            stack.close()
        watcher.close()


@pytest.fixture
async def system(rig: Rig) -> AsyncIterator[System]:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{rig.stack.stack.api_port}")
        found = await sdk.first_autopilot(timeout_s=10.0)
        assert found is not None, "MAVSDK found no autopilot on the API link within 10 s"
        yield found


async def eventually(check: Any, timeout_s: float, what: str, period_s: float = 0.1) -> Any:
    """Poll the async ``check()`` until it returns a true value."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = await check()
        if last:
            return last
        await asyncio.sleep(period_s)
    raise AssertionError(f"{what} not seen within {timeout_s} s (last: {last!r})")


def quat_roll_deg(q: Any) -> float:
    return math.degrees(math.atan2(2.0 * (q.w * q.x + q.y * q.z),
                                   1.0 - 2.0 * (q.x * q.x + q.y * q.y)))


def quat_error_deg(q: Any, roll_deg: float) -> float:
    """Angle between ``q`` and the attitude rolled by ``roll_deg`` (level, heading 0)."""
    half = math.radians(roll_deg) / 2.0
    dot = abs(q.w * math.cos(half) + q.x * math.sin(half))
    norm = math.sqrt(q.w ** 2 + q.x ** 2 + q.y ** 2 + q.z ** 2)
    return math.degrees(2.0 * math.acos(min(1.0, dot / norm)))


async def test_mavsdk_discovers_a_px4_quadrotor(system: System) -> None:
    assert await system.autopilot_type() == Autopilot.PX4
    assert await system.vehicle_type() == Vehicle.MULTICOPTER
    assert 1 in await system.component_ids()
    version = await InfoAsync(system).get_version()
    assert (version.flight_sw_major, version.flight_sw_minor, version.flight_sw_patch) \
        != (0, 0, 0), "AUTOPILOT_VERSION.flight_sw_version must be set"
    params = await ParamAsync(system).get_all_params()
    ints = {p.name: p.value for p in params.int_params}
    floats = {p.name: p.value for p in params.float_params}
    assert ints["SYS_AUTOSTART"] == 4001 and ints["MAV_SYS_ID"] == 1
    assert floats["ATT_KAPPA"] == f32(0.075)
    assert {"ATT_RHO_X", "ATT_RHO_Y", "ATT_RHO_Z", "ATT_GMAX_X", "ATT_GMAX_Y",
            "ATT_GMAX_Z"} <= floats.keys()
    count = ParamStore.for_airframe(load_vehicle()).count  # the one table
    assert len(ints) + len(floats) == count and not params.custom_params
    telemetry = TelemetryAsync(system)  # one plugin: a new one starts from an empty health
    assert await telemetry.flight_mode() == FlightMode.STABILIZED

    async def armable() -> bool:  # SYS_STATUS's pre-arm bit, which scripts wait for to arm
        return (await telemetry.health()).is_armable

    await eventually(armable, 5.0, "telemetry.health().is_armable")


async def test_mavsdk_params_offboard_attitude_hold_and_a_second_gcs(
        rig: Rig, system: System) -> None:
    action, offboard = ActionAsync(system), OffboardAsync(system)
    telemetry, param = TelemetryAsync(system), ParamAsync(system)
    t_start = time.monotonic()

    # parameters: read, set, and a set breaking Theorem 1 (kappa > min(gamma_max)/2)
    assert await param.get_param_float("ATT_KAPPA") == f32(0.075)
    await param.set_param_float("ATT_KAPPA", 0.07)
    assert await param.get_param_float("ATT_KAPPA") == f32(0.07)
    with pytest.raises(ParamError):
        await param.set_param_float("ATT_KAPPA", 0.2)
    assert await param.get_param_float("ATT_KAPPA") == f32(0.07), "refused set changed it"
    await param.set_param_float("ATT_KAPPA", 0.075)
    assert await param.get_param_float("ATT_KAPPA") == f32(0.075)
    hover = await param.get_param_float("MPC_THR_HOVER")

    # arm, then offboard at 20 degrees of roll (thrust: hover over cos(roll), level flight)
    await action.arm()
    await eventually(telemetry.armed, 3.0, "armed")
    thrust = min(1.0, hover / math.cos(math.radians(ROLL_DEG)))
    await offboard.set_attitude(Attitude(ROLL_DEG, 0.0, 0.0, thrust))
    await offboard.start()
    t_offboard = time.monotonic()

    async def in_offboard() -> bool:
        return await telemetry.flight_mode() == FlightMode.OFFBOARD

    await eventually(in_offboard, 3.0, "flight mode OFFBOARD")
    assert await offboard.is_active()

    within: list[float] = []

    async def settled() -> bool:
        euler = await telemetry.attitude_euler()
        q = await telemetry.attitude_quaternion()
        ok = (abs(euler.roll_deg - ROLL_DEG) <= TOLERANCE_DEG
              and abs(euler.pitch_deg) <= TOLERANCE_DEG
              and abs(quat_roll_deg(q) - ROLL_DEG) <= TOLERANCE_DEG
              and quat_error_deg(q, ROLL_DEG) <= TOLERANCE_DEG)
        if not ok:
            within.clear()
            return False
        within.append(time.monotonic())
        return within[-1] - within[0] >= 0.5  # held for half a second

    await eventually(settled, 8.0, f"roll {ROLL_DEG} +- {TOLERANCE_DEG} deg held 0.5 s",
                     period_s=0.05)
    assert any(b[2] == OFFBOARD and b[1] & SAFETY_ARMED for b in rig.watcher.since(t_offboard)), \
        "the second ground station did not see the armed OFFBOARD HEARTBEAT"

    # offboard.stop() asks for Hold (AUTO.LOITER): accepted and reported as HOLD
    await offboard.stop()
    t_stop = time.monotonic()

    async def in_hold() -> bool:
        return await telemetry.flight_mode() == FlightMode.HOLD

    await eventually(in_hold, 3.0, "flight mode HOLD after offboard.stop()")
    await action.disarm()

    async def disarmed() -> bool:
        return not await telemetry.armed()

    await eventually(disarmed, 3.0, "disarmed")
    t_end = time.monotonic()
    await asyncio.sleep(1.2)

    beats = rig.watcher.since(t_start)
    assert len(beats) >= (t_end - t_start) * 0.8, "the second ground station lost HEARTBEATs"
    assert any(b[0] >= t_stop and b[2] == HOLD for b in beats), "no HOLD HEARTBEAT on the GCS"
    assert beats and not beats[-1][1] & SAFETY_ARMED, "the GCS still sees the vehicle armed"


@contextlib.asynccontextmanager
async def status_texts(system: System) -> AsyncIterator[list[str]]:
    """The STATUSTEXTs MAVSDK hands over (chunks joined) while the block runs."""
    texts: list[str] = []

    async def collect() -> None:
        async for status in TelemetryAsync(system).subscribe_status_text():
            texts.append(status.text)

    collector = asyncio.create_task(collect())
    try:
        await asyncio.sleep(0.3)  # subscribed before the block sends anything
        yield texts
    finally:
        collector.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await collector


async def test_mavsdk_is_told_why_a_param_set_is_refused(system: System) -> None:
    param = ParamAsync(system)
    async with status_texts(system) as texts:
        with pytest.raises(ParamError):
            await param.set_param_float("ATT_GMAX_X", 0.1)  # min(gamma_max)/2 < kappa
        assert await param.get_param_float("ATT_GMAX_X") == f32(0.4)
        await eventually(lambda: asyncio.sleep(0, [t for t in texts if "ATT_GMAX_X" in t]),
                         2.0, "a STATUSTEXT about ATT_GMAX_X")
    reason = next(t for t in texts if "ATT_GMAX_X" in t)
    assert "Theorem 1" in reason
    # MAVSDK joins STATUSTEXT chunks (id, chunk_seq) as PX4 sends them: the whole reason,
    # with the bound that was broken, must arrive.
    assert "0.05" in reason, f"reason cut short: {reason!r}"


async def test_mavsdk_mission_uploads_fail_at_once_as_unsupported(system: System) -> None:
    """No missions: each upload is answered UNSUPPORTED (not a 2.5 s TIMEOUT), with a text."""
    async with status_texts(system) as texts:
        item = MissionItem(47.3977, 8.5456, 20.0, 5.0, True, math.nan, math.nan,
                           MissionItem.CameraAction.NONE, math.nan, math.nan, math.nan,
                           math.nan, math.nan, MissionItem.VehicleAction.NONE)
        with pytest.raises(MissionError) as refused:
            await MissionAsync(system).upload_mission(MissionPlan([item]))
        assert refused.value.result.name == "UNSUPPORTED", refused.value
        vertices = [RawItem(i, 5, 5001, 0, 1, 4.0, 0.0, 0.0, 0.0, lat, 85455940, 0.0, 1)
                    for i, lat in enumerate((473977420, 473987420, 473987420))]
        with pytest.raises(MissionRawError) as fence:
            await MissionRawAsync(system).upload_geofence(vertices)
        assert fence.value.result.name == "UNSUPPORTED", fence.value
        await eventually(lambda: asyncio.sleep(0, [t for t in texts if "fence upload" in t]),
                         2.0, "a STATUSTEXT about the fence upload")
    assert any(t.startswith("mission upload refused: no missions") for t in texts), texts
