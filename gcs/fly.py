"""Fly a built-in scenario over MAVLink, as a ground station would.

References go out as SET_ATTITUDE_TARGET with the thrust of the paper's experiments,
``T = m g`` (section 5; normalised, the value of ``MPC_THR_HOVER``: :func:`hover_thrust`),
as ``sitl simulate`` flies them (with the thrust-ignore bit the autopilot's vertical
controller would hold the height instead, and the flight would no longer be the paper's
nor repeat exactly), disturbances as our BA_DISTURBANCE (the
autopilot forwards them to the simulator, which applies them at the commanded simulated
time), and the run is gathered from telemetry: the simulator's ground truth
(HIL_STATE_QUATERNION, forwarded by the autopilot), the AHRS attitude
(ATTITUDE_QUATERNION) and the law's output (BA_CONTROLLER_STATUS).  The summary has the
keys of ``sitl simulate``.

Scenario time starts when the simulator releases the vehicle (its STATUSTEXT
``sim: released at t=...``), i.e. at the first period flown armed.

On a running stack (``gcs fly --connect``) the vehicle is first reset to the scenario's
initial state (:func:`reset_vehicle`: ``MAV_CMD_BA_SIM_RESET`` with its attitude, rates and
height, one final ACK awaited), so that every flight starts as on a fresh stack and many
flights run on one stack.
"""

from __future__ import annotations

import asyncio
import math
import re
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from airframe.vehicle import Vehicle
from autopilot import modes
from autopilot.gain_params import ATT_GAIN_NAMES, gains_from
from autopilot.law import BoundedLaw, Gains
from gcs.client import GcsClient, LinkTimeout
from gcs.command_tools import do_set_mode_params
from gcs.param_tool import read_param
from gcs.progress import Progress
from mavlink_dialect import mavlink
from mavlink_dialect.constants import AUTOPILOT_COMPONENT_ID, height_above_home_m
from mavlink_dialect.fields import text_of
from mavlink_dialect.params_wire import param_name, shortest_float32
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.disturbance import Frame
from sitl.plant import Model
from sitl.scenarios import Scenario
from sitl.simulation import Trajectory

RELEASED = re.compile(r"released at t=([-\d.eE+]+)")
START_TIMEOUT_S = 30.0
RESET_TIMEOUT_S = 10.0
"""Longest wait for the reset's one COMMAND_ACK (s): the autopilot gives its answer (or
MAV_RESULT_FAILED) within 5 s of its own time."""
ARM_TIMEOUT_S = 15.0
LOCKSTEP_OFFBOARD_TIMEOUT_S = 60.0
"""``COM_OF_LOSS_T`` while flying a stack it started in lockstep: the table's maximum.

The ground station is not part of the lockstep: at 40x real time, 60 s of simulated time
is 1.5 s of wall time, so a ground station held up by a busy machine (5 s were 0.13 s
of wall time, and were seen to run out) does not lose OFFBOARD."""


LOCKSTEP_MIN_RATE = 1.5
"""A vehicle whose time ran at least this many times the wall clock is taken as lockstep
(a real-time simulator runs at ``--speed``, 1x unless asked)."""


async def vehicle_gains(client: GcsClient) -> Gains:
    """The gains the vehicle flies: its ATT_* parameters (PARAM_REQUEST_READ)."""
    values = {name: shortest_float32(float((await read_param(client, name)).value))
              for name in ATT_GAIN_NAMES}  # 0.075 as set, not its float32 0.07500000298
    return gains_from(values)


class FlightError(RuntimeError):
    """The flight could not be flown (no vehicle, arming refused, telemetry stopped)."""


@dataclass
class _Row:
    t_us: int
    q: tuple[float, ...]
    omega: tuple[float, float, float]
    alt_m: float
    q_meas: tuple[float, ...] | None = None
    omega_meas: tuple[float, float, float] | None = None
    demand: tuple[float, ...] | None = None
    gamma: tuple[float, ...] | None = None
    fault: bool = False
    motors: tuple[float, ...] | None = None


@dataclass
class FlightTelemetry:
    """Telemetry grouped by control period: truth, then AHRS sample, then law output."""

    rows: list[_Row] = field(default_factory=list)
    released_us: int | None = None
    t0_us: int | None = None
    fell_back: str | None = None
    latest_us: int = 0
    new_row: asyncio.Event = field(default_factory=asyncio.Event)

    def __call__(self, msg: Any) -> None:
        """Take one telemetry message."""
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            self.rows.append(_Row(int(msg.time_usec), tuple(msg.attitude_quaternion),
                                  (msg.rollspeed, msg.pitchspeed, msg.yawspeed),
                                  height_above_home_m(msg.alt)))
            self.latest_us = int(msg.time_usec)
            self.new_row.set()
        elif not self.rows:
            return
        elif kind == "ATTITUDE_QUATERNION":
            row = self.rows[-1]
            row.q_meas = (msg.q1, msg.q2, msg.q3, msg.q4)
            row.omega_meas = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        elif kind == "BA_CONTROLLER_STATUS":
            row = self.rows[-1]
            row.demand = tuple(msg.gamma_unsat_nm)
            row.gamma = tuple(msg.gamma_nm)
            row.fault = bool(msg.fault)
        elif kind == "ACTUATOR_OUTPUT_STATUS":
            self.rows[-1].motors = tuple(msg.actuator[0:4])

    def on_statustext(self, msg: Any) -> None:
        """The simulator's release (the scenario origin) and a loss of OFFBOARD, from STATUSTEXT."""
        text = text_of(msg.text)
        if "offboard setpoints lost" in text and self.t0_us is not None:
            self.fell_back = text
        match = RELEASED.search(text)
        if match and self.released_us is None:
            self.released_us = round(float(match.group(1)) * 1e6)


def simulator_args(scenario: Scenario, *, seed: int, noise: bool = True) -> list[str]:
    """``sitl serve`` options that start the simulator in ``scenario``'s initial state."""
    args = ["--seed", str(seed), "--altitude-m", repr(scenario.altitude_m),
            "--init-euler-deg", ",".join(repr(v) for v in scenario.init_euler_deg),
            "--init-rates-deg-s", ",".join(repr(v) for v in scenario.init_rates_deg_s)]
    if scenario.rate_range_deg_s is not None:
        args += ["--rate-range-deg-s", ",".join(repr(v) for v in scenario.rate_range_deg_s)]
    if not noise:
        args.append("--no-noise")
    return args


async def fly(
    client: GcsClient,
    scenario: Scenario,
    vehicle: Vehicle,
    gains: Gains,
    *,
    seed: int,
    noise: bool,
    lockstep: bool,
    offboard_timeout_s: float | None = None,
    reset: bool = False,
) -> Trajectory:
    """Fly ``scenario`` with the vehicle behind ``client``; returns the gathered trajectory.

    With ``reset`` the vehicle is first reset to the scenario's initial state
    (:func:`reset_vehicle`).  The vehicle is put in OFFBOARD, with setpoints streamed once
    per control period in reaction to its state, then armed.  ``offboard_timeout_s`` sets
    ``COM_OF_LOSS_T`` first (used in lockstep, :data:`LOCKSTEP_OFFBOARD_TIMEOUT_S`).
    """
    rec = FlightTelemetry()
    await client.wait_heartbeat(START_TIMEOUT_S)
    if reset:
        await reset_vehicle(client, scenario)
    client.subscribe(("HIL_STATE_QUATERNION", "ATTITUDE_QUATERNION", "BA_CONTROLLER_STATUS",
                      "ACTUATOR_OUTPUT_STATUS"), rec)
    client.subscribe("STATUSTEXT", rec.on_statustext)
    reference = scenario.reference
    if offboard_timeout_s is not None:
        await _set_param(client, "COM_OF_LOSS_T", offboard_timeout_s)
    every_loop_us = 1000  # shorter than the control period: every loop
    for msg_id in (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                   mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                   mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
                   mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS):
        result = await client.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                           (msg_id, every_loop_us))
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise FlightError(f"the autopilot refused to stream message {msg_id} "
                              f"(COMMAND_ACK result {result})")
    try:
        await client.wait_message("HIL_STATE_QUATERNION", START_TIMEOUT_S)
    except LinkTimeout:
        raise FlightError("the autopilot sends no simulator state (HIL_STATE_QUATERNION): "
                          "is the simulator running?") from None
    period_us = vehicle.control_period_s * 1e6
    thrust = hover_thrust(vehicle)

    def stream(msg: Any) -> None:
        """One setpoint per control period, reacting to the vehicle's state (OFFBOARD)."""
        t0 = rec.t0_us
        tau = 0.0 if t0 is None else (msg.time_usec + period_us - t0) * 1e-6
        if not reference.is_identity or len(rec.rows) % 2 == 0:
            client.set_attitude_target(reference.quaternion(max(tau, 0.0)), thrust)

    client.subscribe("HIL_STATE_QUATERNION", stream)
    await _offboard(client, reference.quaternion(0.0), thrust)
    await _arm(client)
    armed_after = len(rec.rows)
    wall0 = time.perf_counter()
    t0_us = await _release_time(rec, armed_after)
    rec.t0_us = t0_us
    # Times on the simulator's grid t_k = round(k T) us, from the exact k T: whole
    # microseconds added to t0 would drift by one either way with the release period.
    k0 = round(t0_us / period_us)
    for d in scenario.disturbances:
        client.disturbance(d.torque_nm, d.force_n, duration_s=d.duration_s,
                           start_time_usec=round(k0 * period_us + d.start_s * 1e6),
                           frame=int(d.frame))
    end_us = round((k0 + round(scenario.duration_s / vehicle.control_period_s)) * period_us)
    stall_s = 5.0 if lockstep else 2.0
    progress = Progress()  # on a terminal: simulated time and real-time factor
    while rec.latest_us < end_us:
        rec.new_row.clear()
        try:  # not wait_for: Python 3.11's loses a cancel (SIGTERM) when the row came too
            async with asyncio.timeout(stall_s):
                await rec.new_row.wait()
        except TimeoutError:
            progress.done()
            raise FlightError(f"telemetry stopped at t={rec.latest_us * 1e-6:.3f} s") from None
        if rec.fell_back:
            progress.done()
            raise FlightError(f"the vehicle left OFFBOARD: {rec.fell_back}")
        flown_s = (rec.latest_us - t0_us) * 1e-6
        elapsed = time.perf_counter() - wall0
        progress.update(f"{scenario.name}: {flown_s:5.1f} of {scenario.duration_s:g} s "
                        f"simulated, {flown_s / elapsed if elapsed > 0 else 0.0:.1f}x real time")
    progress.done()
    wall = time.perf_counter() - wall0
    return _trajectory(rec, scenario, vehicle, gains, t0_us, end_us, seed, noise, wall)


def reset_params(scenario: Scenario) -> tuple[float, ...]:
    """``MAV_CMD_BA_SIM_RESET`` params of ``scenario``'s start (deg, deg/s, m)."""
    return (*scenario.init_euler_deg, *scenario.init_rates_deg_s, scenario.altitude_m)


async def reset_vehicle(client: GcsClient, scenario: Scenario) -> None:
    """Reset the simulated vehicle to ``scenario``'s initial state; returns once ACCEPTED.

    The autopilot disarms, returns to STABILIZED and forwards the reset to the simulator;
    its one COMMAND_ACK comes once samples of the new state arrive.  A refusal raises
    :class:`FlightError` with the result and the reason the vehicle gave (STATUSTEXT).
    """
    texts: list[str] = []
    assembler = StatusTextAssembler()

    def keep(msg: Any) -> None:
        got = assembler.add(msg)
        if got is not None:
            texts.append(got[1])

    undo = client.subscribe("STATUSTEXT", keep)
    try:
        result = await client.command_long(mavlink.MAV_CMD_BA_SIM_RESET, reset_params(scenario),
                                           timeout_s=RESET_TIMEOUT_S, retries=1)
    except LinkTimeout:
        raise FlightError(f"no answer to the reset (MAV_CMD_BA_SIM_RESET) within "
                          f"{RESET_TIMEOUT_S:g} s{client.silence_hint()}") from None
    finally:
        undo()
    if result != mavlink.MAV_RESULT_ACCEPTED:
        name = mavlink.enums["MAV_RESULT"].get(result)
        why = [t for t in texts if "reset" in t]
        raise FlightError(f"the vehicle refused the reset to the scenario's start (COMMAND_ACK "
                          f"{name.name if name else result})"
                          + (f": {why[-1]}" if why else ""))


async def _set_param(client: GcsClient, name: str, value: float) -> None:
    """PARAM_SET of a REAL32 parameter, checked against the PARAM_VALUE echo."""
    waiter = asyncio.create_task(client.wait_message(
        "PARAM_VALUE", 2.0, lambda m: param_name(m) == name))
    await asyncio.sleep(0)
    client.send(mavlink.MAVLink_param_set_message(client.target_system, AUTOPILOT_COMPONENT_ID,
                                                  name.encode(), value,
                                                  mavlink.MAV_PARAM_TYPE_REAL32))
    echo = await waiter
    if abs(echo.param_value - value) > 1e-6 * max(1.0, abs(value)):
        raise FlightError(f"the autopilot refused {name} = {value}")


def hover_thrust(vehicle: Vehicle) -> float:
    """``m g`` as a fraction of the maximum thrust (0..1): the autopilot's ``MPC_THR_HOVER``."""
    return min(1.0, vehicle.hover_thrust_n / vehicle.geometry.max_thrust_n)


async def _offboard(client: GcsClient, q0: tuple[float, ...], thrust: float) -> None:
    """Stream the first setpoint, then switch to OFFBOARD (as PX4 requires)."""
    deadline = time.monotonic() + ARM_TIMEOUT_S
    while True:
        for _ in range(3):
            client.set_attitude_target(q0, thrust)
            await asyncio.sleep(0.01)
        result = await client.command_long(
            mavlink.MAV_CMD_DO_SET_MODE, do_set_mode_params(modes.FlightMode.OFFBOARD))
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        if time.monotonic() > deadline:
            raise FlightError(f"OFFBOARD refused (COMMAND_ACK result {result})")


async def _arm(client: GcsClient) -> None:
    deadline = time.monotonic() + ARM_TIMEOUT_S
    while True:
        result = await client.arm(True)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        if result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED or time.monotonic() > deadline:
            raise FlightError(f"arming refused (COMMAND_ACK result {result})")
        await asyncio.sleep(0.1)


async def _release_time(rec: FlightTelemetry, armed_after: int) -> int:
    """Scenario origin: the simulator's release time, else the first state after arming."""
    for _ in range(100):
        if rec.released_us is not None:
            # The message prints the time rounded; take the period it names.
            return min((r.t_us for r in rec.rows), key=lambda t: abs(t - rec.released_us))
        await asyncio.sleep(0.02)
    if len(rec.rows) > armed_after:
        return rec.rows[armed_after].t_us
    raise FlightError("no telemetry after arming")


def _trajectory(rec: FlightTelemetry, scenario: Scenario, vehicle: Vehicle, gains: Gains,
                t0_us: int, end_us: int, seed: int, noise: bool, wall_s: float) -> Trajectory:
    rows = [r for r in rec.rows if t0_us <= r.t_us <= end_us and r.gamma is not None]
    period_us = vehicle.control_period_s * 1e6
    if not rows:
        raise FlightError("no complete telemetry rows in the flight")
    # k T since the release in whole microseconds, as the wire carries time: the same for
    # any release period (t_k - t_0 of the rounded times would differ by 1 us with k_0)
    t = np.array([round(round((r.t_us - t0_us) / period_us) * period_us) for r in rows]) * 1e-6
    nan3 = (math.nan,) * 3
    q = np.array([r.q for r in rows])
    q_ref = np.array([scenario.reference.quaternion(tt) for tt in t])
    n = len(rows)
    dist = np.zeros((n, 3))
    for d in scenario.disturbances:
        if d.frame is Frame.BODY:
            active = (t >= d.start_s) & (t < d.start_s + d.duration_s)
            dist[active] += np.array(d.torque_nm)
    gamma = np.array([r.gamma for r in rows])
    return Trajectory(
        scenario=scenario, model=Model.QUADROTOR, law=BoundedLaw(gains), vehicle=vehicle,
        seed=seed, noise=noise, t_s=t, q=q, omega_rad_s=np.array([r.omega for r in rows]),
        q_ref=q_ref, q_meas=np.array([r.q_meas or (math.nan,) * 4 for r in rows]),
        omega_meas_rad_s=np.array([r.omega_meas or nan3 for r in rows]),
        demand_nm=np.array([r.demand or nan3 for r in rows]), gamma_nm=gamma,
        applied_nm=np.full((n, 3), np.nan),  # the rotors' torque is not in the telemetry
        disturbance_nm=dist, fault=np.array([r.fault for r in rows]),
        motor_commands=np.array([r.motors or (math.nan,) * 4 for r in rows]),
        rotor_speeds_rad_s=np.full((n, 4), np.nan),
        position_m=np.column_stack([np.zeros(n), np.zeros(n),
                                    -np.array([r.alt_m for r in rows])]),
        wall_time_s=wall_s,
    )
