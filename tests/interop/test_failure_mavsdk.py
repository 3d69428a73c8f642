"""Issue 12's acceptance for failure injection with MAVSDK 4 (``mavsdk.asyncio``).

MAVSDK's Failure plugin turns motor 1 off in flight: the simulator's rotor 1 stops, and the
telemetry and the flight log show it.  A real simulator and autopilot in real time (MAVSDK
works on the wall clock), 300 m up so that the vehicle never reaches the ground during the
test; MAVSDK on the autopilot's API link, as on PX4's.  As PX4, the injection is refused
until ``SYS_FAILURE_EN`` is 1 (set with the Param plugin).  The rotor speeds are the
simulator's NAMED_VALUE_FLOAT ``ROT1_RAD_S`` .. ``ROT4_RAD_S``, forwarded by the autopilot,
read here with MAVSDK's MavlinkDirect plugin; the motor commands the autopilot keeps
sending are its ACTUATOR_OUTPUT_STATUS.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import AsyncIterator, Iterator
from typing import Any

import pytest
from live_stack import LiveStack
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import (
    FailureAsync,
    FailureError,
    FailureResult,
    FailureType,
    FailureUnit,
)
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from mavlink_dialect import mavlink as _M
from mavlink_dialect.constants import SIM_COMPONENT_ID
from mavlink_dialect.fields import text_of

# MAVSDK's C++ library in a child pytest (tests/own_process.py): a crash in it (one SIGABRT
# in mavsdk_destroy killed a whole CI run) fails this test with its output, not the suite.
# Each test is its own session there: the module-scoped stack starts once per test.
pytestmark = [pytest.mark.timeout(90), pytest.mark.own_process]


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveStack]:
    live = LiveStack(tmp_path_factory.mktemp("failure_mavsdk_log"),
                     sim_args=["--altitude-m", "300"])
    try:
        yield live
    finally:
        live.close()


@pytest.fixture
async def system(stack: LiveStack) -> AsyncIterator[System]:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{stack.stack.api_port}")
        found = await sdk.first_autopilot(timeout_s=10.0)
        assert found is not None, "MAVSDK found no autopilot on the API link within 10 s"
        yield found


async def eventually(check: Any, timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = check()
        if last:
            return last
        await asyncio.sleep(0.05)
    raise AssertionError(f"{what} not seen within {timeout_s} s (last: {last!r})")


class Collector:
    """Background MAVSDK subscriptions: the rotor speeds and the status texts."""

    def __init__(self, system: System) -> None:
        self.rotors: list[tuple[float, str, float]] = []  # wall time, name, rad/s
        self.texts: list[str] = []
        self.tasks = [asyncio.create_task(self._rotors(MavlinkDirectAsync(system))),
                      asyncio.create_task(self._texts(TelemetryAsync(system)))]

    async def _rotors(self, direct: MavlinkDirectAsync) -> None:
        async for msg in direct.subscribe_message("NAMED_VALUE_FLOAT"):
            fields = json.loads(msg.fields_json)
            name = str(fields.get("name", "")).rstrip("\x00")
            if name.startswith("ROT"):
                self.rotors.append((time.monotonic(), name, float(fields["value"])))

    async def _texts(self, telemetry: TelemetryAsync) -> None:
        async for status in telemetry.subscribe_status_text():
            self.texts.append(status.text)

    def latest(self, name: str, since: float) -> float | None:
        values = [v for t, n, v in self.rotors if n == name and t >= since]
        return values[-1] if values else None

    async def close(self) -> None:
        for task in self.tasks:
            task.cancel()
        for task in self.tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task


async def test_mavsdk_failure_plugin_turns_motor_1_off_in_flight(
        stack: LiveStack, system: System) -> None:
    param, action, telemetry = ParamAsync(system), ActionAsync(system), TelemetryAsync(system)
    seen = Collector(system)
    try:
        # refused as PX4 refuses it while SYS_FAILURE_EN is 0 (the default)
        assert await param.get_param_int("SYS_FAILURE_EN") == 0
        with pytest.raises(FailureError) as refused:
            await FailureAsync(system).inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
        # DISABLED: MAVSDK read SYS_FAILURE_EN itself; DENIED: the autopilot's answer
        assert refused.value.result in (FailureResult.DISABLED, FailureResult.DENIED)
        asked = refused.value.result == FailureResult.DENIED
        await param.set_param_int("SYS_FAILURE_EN", 1)
        assert await param.get_param_int("SYS_FAILURE_EN") == 1

        await action.arm()
        t_armed = time.monotonic()
        deadline = time.monotonic() + 5.0
        while not await telemetry.armed():
            assert time.monotonic() < deadline, "not armed within 5 s"
            await asyncio.sleep(0.05)
        await eventually(lambda: (seen.latest("ROT1_RAD_S", t_armed + 0.5) or 0.0) > 100.0,
                         10.0, "rotor 1 spinning (ROT1_RAD_S > 100 rad/s)")

        failure = FailureAsync(system)  # made now: it reads SYS_FAILURE_EN = 1
        await failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)  # raises if refused
        t_off = time.monotonic()
        await eventually(lambda: [t for t in seen.texts if "motor 1 off" in t], 5.0,
                         "the STATUSTEXT 'sim: failure injected: motor 1 off'")
        await eventually(lambda: (seen.latest("ROT1_RAD_S", t_off + 0.3) or 1e9) < 1.0,
                         10.0, "rotor 1 stopped (ROT1_RAD_S < 1 rad/s)")
        rot2 = seen.latest("ROT2_RAD_S", t_off + 0.3)
        assert rot2 is not None and rot2 > 50.0, rot2
        await action.disarm()
    finally:
        await seen.close()

    log = stack.log()
    longs = [r.msg for r in log if r.msg.get_type() == "COMMAND_LONG"
             and r.msg.command == _M.MAV_CMD_INJECT_FAILURE]
    assert any(m.target_component == SIM_COMPONENT_ID and (m.param1, m.param2, m.param3)
               == (_M.FAILURE_UNIT_SYSTEM_MOTOR, _M.FAILURE_TYPE_OFF, 1) for m in longs)
    acks = [(r.msg.get_srcComponent(), r.msg.result) for r in log
            if r.msg.get_type() == "COMMAND_ACK" and r.msg.command == _M.MAV_CMD_INJECT_FAILURE]
    assert (SIM_COMPONENT_ID, _M.MAV_RESULT_ACCEPTED) in acks  # the simulator's
    assert (1, _M.MAV_RESULT_ACCEPTED) in acks  # the autopilot's to MAVSDK
    assert not asked or (1, _M.MAV_RESULT_DENIED) in acks  # the refusal while disabled
    assert any("motor 1 off" in text_of(r.msg.text) for r in log
               if r.msg.get_type() == "STATUSTEXT")
    rot1_log = [r.msg.value for r in log if r.msg.get_type() == "NAMED_VALUE_FLOAT"
                and text_of(r.msg.name) == "ROT1_RAD_S"]
    assert max(rot1_log) > 100.0 and min(rot1_log) < 1.0
    commanded = [r.msg.controls[0] for r in log if r.msg.get_type() == "HIL_ACTUATOR_CONTROLS"
                 and r.msg.mode & _M.MAV_MODE_FLAG_SAFETY_ARMED]
    assert commanded and max(commanded[-50:]) > 0.1  # the autopilot still commands rotor 1
