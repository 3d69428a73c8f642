"""Fly a built-in scenario over MAVLink, as a ground station would.

References go out as SET_ATTITUDE_TARGET, disturbances as our BA_DISTURBANCE (the
autopilot forwards them to the simulator, which applies them at the commanded simulated
time), and the run is gathered from telemetry: the simulator's ground truth
(HIL_STATE_QUATERNION, forwarded by the autopilot), the AHRS attitude
(ATTITUDE_QUATERNION) and the law's output (BA_CONTROLLER_STATUS).  The summary has the
keys of ``sitl simulate``.

Scenario time starts when the simulator releases the vehicle (its STATUSTEXT
``sim: released at t=...``), i.e. at the first period flown armed.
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
from autopilot.law import BoundedLaw, Gains
from gcs.client import GcsClient, LinkTimeout
from gcs.command_tools import do_set_mode_params
from mavlink_dialect import mavlink
from mavlink_dialect.constants import AUTOPILOT_COMPONENT_ID, height_above_home_m
from mavlink_dialect.fields import text_of
from mavlink_dialect.params_wire import param_name
from sitl.disturbance import Frame
from sitl.plant import Model
from sitl.scenarios import Scenario
from sitl.simulation import Trajectory

RELEASED = re.compile(r"released at t=([-\d.eE+]+)")
START_TIMEOUT_S = 30.0
ARM_TIMEOUT_S = 15.0
LOCKSTEP_OFFBOARD_TIMEOUT_S = 60.0
"""``COM_OF_LOSS_T`` while flying a stack it started in lockstep: the table's maximum.

The ground station is not part of the lockstep: at 40x real time, 60 s of simulated time
is 1.5 s of wall time, so a ground station held up by a busy machine (5 s were 0.13 s
of wall time, and were seen to run out) does not lose OFFBOARD."""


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
) -> Trajectory:
    """Fly ``scenario`` with the vehicle behind ``client``; returns the gathered trajectory.

    The vehicle is put in OFFBOARD, with setpoints streamed once per control period in
    reaction to its state, then armed.  ``offboard_timeout_s`` sets ``COM_OF_LOSS_T``
    first (used in lockstep, :data:`LOCKSTEP_OFFBOARD_TIMEOUT_S`).
    """
    rec = FlightTelemetry()
    client.subscribe(("HIL_STATE_QUATERNION", "ATTITUDE_QUATERNION", "BA_CONTROLLER_STATUS",
                      "ACTUATOR_OUTPUT_STATUS"), rec)
    client.subscribe("STATUSTEXT", rec.on_statustext)
    await client.wait_heartbeat(START_TIMEOUT_S)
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

    def stream(msg: Any) -> None:
        """One setpoint per control period, reacting to the vehicle's state (OFFBOARD)."""
        t0 = rec.t0_us
        tau = 0.0 if t0 is None else (msg.time_usec + period_us - t0) * 1e-6
        if not reference.is_identity or len(rec.rows) % 2 == 0:
            client.set_attitude_target(reference.quaternion(max(tau, 0.0)))

    client.subscribe("HIL_STATE_QUATERNION", stream)
    await _offboard(client, reference.quaternion(0.0))
    await _arm(client)
    armed_after = len(rec.rows)
    wall0 = time.perf_counter()
    t0_us = await _release_time(rec, armed_after)
    rec.t0_us = t0_us
    for d in scenario.disturbances:
        client.disturbance(d.torque_nm, d.force_n, duration_s=d.duration_s,
                           start_time_usec=t0_us + round(d.start_s * 1e6), frame=int(d.frame))
    end_us = t0_us + round(scenario.duration_s * 1e6)
    stall_s = 5.0 if lockstep else 2.0
    while rec.latest_us < end_us:
        rec.new_row.clear()
        try:  # not wait_for: Python 3.11's loses a cancel (SIGTERM) when the row came too
            async with asyncio.timeout(stall_s):
                await rec.new_row.wait()
        except TimeoutError:
            raise FlightError(f"telemetry stopped at t={rec.latest_us * 1e-6:.3f} s") from None
        if rec.fell_back:
            raise FlightError(f"the vehicle left OFFBOARD: {rec.fell_back}")
    wall = time.perf_counter() - wall0
    return _trajectory(rec, scenario, vehicle, gains, t0_us, end_us, seed, noise, wall)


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


async def _offboard(client: GcsClient, q0: tuple[float, ...]) -> None:
    """Stream the first setpoint, then switch to OFFBOARD (as PX4 requires)."""
    deadline = time.monotonic() + ARM_TIMEOUT_S
    while True:
        for _ in range(3):
            client.set_attitude_target(q0)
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
    if not rows:
        raise FlightError("no complete telemetry rows in the flight")
    t = np.array([(r.t_us - t0_us) * 1e-6 for r in rows])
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
