"""A ground station inside the lockstep (MAV_CMD_BA_GCS_LOCKSTEP): scripted flights repeat.

Real ``sitl serve --lockstep`` and ``autopilot --lockstep`` processes
(:class:`sitl.stack.Stack`), a :class:`gcs.client.GcsClient` in the gate.  The script
reacts to each step's BA_LOCKSTEP (the client answers after its subscribers): the scenario
origin is the simulator's release (its STATUSTEXT comes before the turn of the step it
names), a push of torque is sent "now" for the step at 0.3 s and a roll step of 20 deg is
the setpoint from the step at 0.5 s.  Three flights on one stack, reset between, while two
processes burn the CPU, give the same trajectory to the bit; the same script with the roll
step one step late gives another (what a ground station outside the lockstep gets, by a
load-dependent number of steps, see :mod:`autopilot.services.lockstep_gate`).
"""

from __future__ import annotations

import asyncio
import math
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from airframe.vehicle import load_vehicle
from autopilot import modes
from gcs.client import GcsClient
from gcs.command_tools import do_set_mode_params
from gcs.fly import hover_thrust, reset_vehicle
from mavlink_dialect import mavlink
from mavlink_dialect.fields import text_of
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.metrics import geodesic_error_deg, settle_time_s
from sitl.scenarios import Scenario
from sitl.stack import Stack

VEHICLE = load_vehicle()
RATE_HZ = VEHICLE.ahrs.rate_hz
PERIOD_US = 1e6 / RATE_HZ
STEPS = 228  # 3 s
ROLL_STEP = 38  # 0.5 s: the first step of the roll reference
PUSH_STEP = 23  # the first step at or after 0.3 s (22.8 periods)
PUSH_NM = (0.0, 0.06, 0.0)
PUSH_S = 0.1  # 7.6 periods: no step at the edge of the push
ROLL_DEG = 20.0
START = Scenario(name="gate", description="", duration_s=STEPS / RATE_HZ,
                 init_euler_deg=(-10.0, 5.0, 0.0), altitude_m=10.0)
RELEASED = re.compile(r"released at t=([-\d.]+)")
WAIT_S = 60.0  # generous: the machine may be busy; nothing here is timed


def roll_q(deg: float) -> tuple[float, float, float, float]:
    half = math.radians(deg) / 2
    return (math.cos(half), math.sin(half), 0.0, 0.0)


@dataclass
class Script:
    """What the ground station does at each step, and what it records."""

    client: GcsClient
    roll_step: int = ROLL_STEP
    t0_us: int | None = None
    released_text_us: int | None = None
    states: dict[int, tuple[float, ...]] = field(default_factory=dict)
    gammas: dict[int, tuple[float, ...]] = field(default_factory=dict)
    texts: list[str] = field(default_factory=list)
    done: asyncio.Event = field(default_factory=asyncio.Event)
    assembler: StatusTextAssembler = field(default_factory=StatusTextAssembler)

    def subscribe(self) -> list[Callable[[], None]]:
        c = self.client
        return [c.subscribe("STATUSTEXT", self.on_text),
                c.subscribe("HIL_STATE_QUATERNION", self.on_state),
                c.subscribe("BA_CONTROLLER_STATUS", self.on_status),
                c.subscribe("BA_LOCKSTEP", self.on_turn)]

    def on_text(self, msg: Any) -> None:
        got = self.assembler.add(msg)
        if got is None:
            return
        self.texts.append(got[1])
        match = RELEASED.search(got[1])
        if match and self.released_text_us is None:
            self.released_text_us = round(float(match.group(1)) * 1e6)

    def on_state(self, msg: Any) -> None:
        self.states[int(msg.time_usec)] = (*msg.attitude_quaternion, msg.rollspeed,
                                           msg.pitchspeed, msg.yawspeed)

    def on_status(self, msg: Any) -> None:
        self.gammas[int(msg.time_usec)] = tuple(msg.gamma_nm)

    def on_turn(self, msg: Any) -> None:
        """Step ``n`` since the release is done: the setpoint (and the push) for ``n + 1``."""
        t = int(msg.time_usec)
        if self.t0_us is None and self.released_text_us is not None:
            self.t0_us = t  # the release's text came before this, the turn of its step
        n = -1 if self.t0_us is None else round((t - self.t0_us) / PERIOD_US)
        roll = ROLL_DEG if n + 1 >= self.roll_step else 0.0
        self.client.set_attitude_target(roll_q(roll), hover_thrust(VEHICLE))
        if n + 1 == PUSH_STEP:
            self.client.disturbance(PUSH_NM, duration_s=PUSH_S)
        if n >= STEPS:
            self.done.set()

    def flight(self) -> dict[str, Any]:
        """The arrays and the summary of the steps 0..STEPS since the release."""
        assert self.t0_us is not None and self.released_text_us is not None
        assert abs(self.t0_us - self.released_text_us) <= 500  # the text names this step
        times = sorted(t for t in self.states if self.t0_us <= t)[:STEPS + 1]
        assert len(times) == STEPS + 1 and all(t in self.gammas for t in times)
        rows = np.array([self.states[t] for t in times])
        gamma = np.array([self.gammas[t] for t in times])
        t_s = np.arange(STEPS + 1) / RATE_HZ
        q_ref = np.array([roll_q(ROLL_DEG if n >= self.roll_step else 0.0)
                          for n in range(STEPS + 1)])
        err = geodesic_error_deg(rows[:, :4], q_ref)
        after = t_s >= self.roll_step / RATE_HZ
        summary = {"settle_time_s": settle_time_s(t_s[after], err[after] > 5.0),
                   "final_error_deg": float(err[-1]), "max_error_deg": float(err.max()),
                   "max_abs_torque_nm": np.abs(gamma).max(axis=0).tolist(),
                   "max_abs_rate_rad_s": np.abs(rows[:, 4:]).max(axis=0).tolist()}
        return {"q": rows[:, :4], "omega": rows[:, 4:], "gamma": gamma, "summary": summary}


async def command_ok(client: GcsClient, command: int, params: tuple[float, ...]) -> None:
    result = await client.command_long(command, params, timeout_s=5.0)
    assert result == mavlink.MAV_RESULT_ACCEPTED, (command, result)


async def fly(client: GcsClient, roll_step: int = ROLL_STEP) -> dict[str, Any]:
    """Reset, join, OFFBOARD, arm, fly STEPS steps from the release, leave, disarm."""
    await reset_vehicle(client, START)
    script = Script(client, roll_step)
    undo = script.subscribe()
    try:
        assert await client.join_lockstep() == mavlink.MAV_RESULT_ACCEPTED
        for _ in range(2):  # the setpoint stream first (PX4's rule for OFFBOARD)
            await client.wait_message("BA_LOCKSTEP", WAIT_S)
        await command_ok(client, mavlink.MAV_CMD_DO_SET_MODE,
                         do_set_mode_params(modes.FlightMode.OFFBOARD))
        await command_ok(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
        await asyncio.wait_for(script.done.wait(), WAIT_S)
        assert await client.leave_lockstep() == mavlink.MAV_RESULT_ACCEPTED
        await command_ok(client, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,))
    finally:
        for u in undo:
            u()
    assert not [t for t in script.texts if "no answer" in t], script.texts
    return script.flight()


def burn_cpu(child_process: Callable[..., Any]) -> None:
    """Two processes spinning (this machine's two cores, and more where there are more)."""
    for _ in range(2):
        child_process([sys.executable, "-c", "while True: pass"])


async def test_scripted_flights_in_the_gate_repeat_to_the_bit_under_load(
        child_process: Callable[..., Any]) -> None:
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=True, sim_args=["--test-stand"])
    await stack.start()
    try:
        await client.wait_heartbeat(WAIT_S)
        await set_param(client, "COM_LS_GCS_T", 30.0)  # the test is not about the timeout
        for msg_id in (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                       mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS):
            await command_ok(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1000))
        await client.wait_message("HIL_STATE_QUATERNION", WAIT_S)  # the simulator is there
        burn_cpu(child_process)
        flights = [await fly(client) for _ in range(3)]
        late = await fly(client, ROLL_STEP + 1)
    finally:
        client.close()
        await stack.stop()
    first = flights[0]
    assert first["summary"]["max_error_deg"] > 10.0  # it flew the step
    assert first["summary"]["settle_time_s"] is not None
    for other in flights[1:]:
        assert other["summary"] == first["summary"]
        for key in ("q", "omega", "gamma"):
            assert np.array_equal(other[key], first[key]), key
    # one step later is another trajectory: the equality above can fail
    assert not np.array_equal(late["q"], first["q"])
    assert late["summary"] != first["summary"]


async def set_param(client: GcsClient, name: str, value: float) -> None:
    waiter = asyncio.create_task(client.wait_message(
        "PARAM_VALUE", 5.0, lambda m: text_of(m.param_id) == name))
    await asyncio.sleep(0)
    client.send(mavlink.MAVLink_param_set_message(
        client.target_system, client.target_component, name.encode(), value,
        mavlink.MAV_PARAM_TYPE_REAL32))
    assert (await waiter).param_value == pytest.approx(value)


async def test_a_silent_holder_is_dropped_after_the_timeout_and_the_vehicle_goes_on() -> None:
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=True)
    await stack.start()
    dropped = ("lockstep gate: no answer from ground station 255/190 in 0.5 s: dropped, the "
               "vehicle goes on")
    assembler = StatusTextAssembler()
    turns: list[int] = []
    states: list[int] = []
    at_drop: list[tuple[int, int]] = []  # (turns, the last state's time) when dropped

    def on_text(msg: Any) -> None:
        if (got := assembler.add(msg)) is not None and got[1] == dropped:
            at_drop.append((len(turns), max(states)))

    def on_turn(msg: Any) -> None:
        turns.append(int(msg.time_usec))
        client.answering_lockstep = False  # the station hangs after its first turn

    try:
        await client.wait_heartbeat(WAIT_S)
        await set_param(client, "COM_LS_GCS_T", 0.5)
        await command_ok(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                         (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 1000))
        client.subscribe("STATUSTEXT", on_text)
        client.subscribe("HIL_STATE_QUATERNION", lambda m: states.append(int(m.time_usec)))
        client.subscribe("BA_LOCKSTEP", on_turn)
        assert await client.join_lockstep() == mavlink.MAV_RESULT_ACCEPTED
        for _ in range(int(WAIT_S / 0.05)):
            await asyncio.sleep(0.05)
            if at_drop:
                break
        assert at_drop, "no STATUSTEXT of the drop"
        n_turns, last_state_us = at_drop[0]
        assert n_turns == 1  # one turn, never answered: the vehicle waited at its step
        assert last_state_us == turns[0]
        await client.wait_message("HIL_STATE_QUATERNION", WAIT_S,
                                  lambda m: m.time_usec > turns[0] + 100 * PERIOD_US)
        assert len(turns) == 1  # alone again: no more turns
        assert await client.leave_lockstep() == mavlink.MAV_RESULT_ACCEPTED  # nothing to leave
    finally:
        client.close()
        await stack.stop()


async def test_joining_a_real_time_vehicle_is_denied_with_a_text() -> None:
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=False)
    await stack.start()
    assembler = StatusTextAssembler()
    texts: list[str] = []
    client.subscribe("STATUSTEXT", lambda m: (got := assembler.add(m)) is not None
                     and texts.append(got[1]))
    try:
        await client.wait_heartbeat(WAIT_S)
        assert await client.join_lockstep() == mavlink.MAV_RESULT_DENIED
        assert not client.answering_lockstep
        for _ in range(100):  # the text is sent before the ACK: here by now, or nearly
            if texts:
                break
            await asyncio.sleep(0.05)
        assert "lockstep gate: refused: the autopilot runs in real time (a ground station " \
               "never delays a control step)" in texts, texts
    finally:
        client.close()
        await stack.stop()
