"""Fly a scenario over MAVLink, as a ground station would.

References go out as SET_ATTITUDE_TARGET, one per control period: the reference's
attitude (a built-in :class:`~sitl.scenarios.Reference` or a scenario file's piecewise
:class:`~sitl.reference_profile.Profile`) and its thrust: by default that of the paper's
experiments, ``T = m g`` (section 5; normalised, the value of ``MPC_THR_HOVER``:
:func:`hover_thrust`), as ``sitl simulate`` flies them; a profile's ``thrust`` (0..1) as
given; its ``hold_height`` as the thrust-ignore bit (type_mask 64: the autopilot's vertical
controller holds the height).  Disturbances go out as our BA_DISTURBANCE, in body or world
axes, before the vehicle is armed, each timed from the release (time_base RELEASE,
:func:`sitl.hil_messages.release_timing`; the autopilot forwards them to the simulator,
which schedules them as the release period starts: one at 0 s acts in that period, as in
``sitl simulate``), and the run is gathered from telemetry: the simulator's ground truth
(HIL_STATE_QUATERNION, forwarded by the autopilot), the AHRS attitude
(ATTITUDE_QUATERNION) and the law's output (BA_CONTROLLER_STATUS).  The summary has the
keys of ``sitl simulate``.

Scenario time starts when the simulator releases the vehicle (its STATUSTEXT
``sim: released at t=...``), i.e. at the first period flown armed.  In lockstep the flight
is flown in the autopilot's lockstep gate (``MAV_CMD_BA_GCS_LOCKSTEP``,
:mod:`autopilot.services.lockstep_gate`): each control step waits for this station's
answer, and the setpoint sent on step ``k``'s state reaches the vehicle before step
``k + 1``, whatever the machine's load: a flight repeats to the bit.  A vehicle that
refuses the gate (real time, another station in it) is flown outside it.

On a running stack (``gcs fly --connect``, the regression runner) the simulator is first
set up for the scenario (``MAV_CMD_BA_SIM_SETUP``: seed, noise, test stand, rate-gyro
range, :mod:`gcs.flight_setup`) and the vehicle reset to its initial state
(:func:`reset_vehicle`: ``MAV_CMD_BA_SIM_RESET`` with its attitude, rates and height, one
final ACK awaited each), so that every flight repeats the flight of a fresh stack started
with the scenario's options, and many flights run on one stack.
"""
from __future__ import annotations

import asyncio
import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from airframe.vehicle import Vehicle
from autopilot import modes
from autopilot import quaternion as quat
from autopilot.law import BoundedLaw, Gains
from gcs.client import GcsClient, LinkTimeout
from gcs.command_tools import do_set_mode_params
from gcs.flight_setup import RESET_TIMEOUT_S as RESET_TIMEOUT_S
from gcs.flight_setup import FlightError as FlightError
from gcs.flight_setup import reset_params as reset_params
from gcs.flight_setup import reset_vehicle as reset_vehicle
from gcs.flight_setup import set_param as _set_param
from gcs.flight_setup import set_vehicle_gains as set_vehicle_gains
from gcs.flight_setup import setup_simulator
from gcs.flight_setup import vehicle_file_for as vehicle_file_for
from gcs.flight_setup import vehicle_gains as vehicle_gains
from gcs.fly_plan import simulator_args as simulator_args
from gcs.progress import Progress
from mavlink_dialect import mavlink
from mavlink_dialect.constants import height_above_home_m
from mavlink_dialect.fields import text_of
from sitl.disturbance import Frame
from sitl.hil_messages import RELEASED, release_timing
from sitl.plant import Model
from sitl.scenarios import Scenario

if TYPE_CHECKING:  # numpy: imported by the trajectory, once flown
    import numpy as np

    from sitl.simulation import Trajectory

START_TIMEOUT_S = 30.0
ARM_TIMEOUT_S = 15.0
RELEASE_TIMEOUT_S = 2.0
"""Longest wait for the simulator's ``sim: released at t=...`` after the arming's ACK (s)."""
RETRY_WAIT_S = 0.5
"""A refused OFFBOARD or arming is asked again at the next state or sample, or after this."""
LOCKSTEP_OFFBOARD_TIMEOUT_S = 60.0
"""``COM_OF_LOSS_T`` while flying a stack it started in lockstep: the table's maximum.

Outside the lockstep gate (a vehicle that refuses the join) the ground station is not part
of the lockstep: at 40x real time, 60 s of simulated time is 1.5 s of wall time, so a
ground station held up by a busy machine (5 s were 0.13 s of wall time, and were seen to
run out) does not lose OFFBOARD."""


PROGRESS_TICK_S = 0.1
"""The flight's loop wakes this often (s) for the progress line and the stall check."""
LOCKSTEP_MIN_RATE = 1.5
"""A vehicle whose time ran at least this many times the wall clock is taken as lockstep
(a real-time simulator runs at ``--speed``, 1x unless asked)."""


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
    gate_lost: str | None = None
    """The vehicle's text when it dropped this station from its lockstep gate."""
    latest_us: int = 0
    end_us: int | None = None
    """The flight's last period: :attr:`finished` is set once a state of it arrives."""
    finished: asyncio.Event = field(default_factory=asyncio.Event)
    """Set at the end of the flight, or when it cannot go on (OFFBOARD or the gate lost)."""
    released: asyncio.Event = field(default_factory=asyncio.Event)

    def __call__(self, msg: Any) -> None:
        """Take one telemetry message."""
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION":
            self.rows.append(_Row(int(msg.time_usec), tuple(msg.attitude_quaternion),
                                  (msg.rollspeed, msg.pitchspeed, msg.yawspeed),
                                  height_above_home_m(msg.alt)))
            self.latest_us = int(msg.time_usec)
            if self.end_us is not None and self.latest_us >= self.end_us:
                self.finished.set()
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
            self.finished.set()
        if text.startswith("lockstep gate") and "dropped" in text:
            self.gate_lost = text
            self.finished.set()
        match = RELEASED.search(text)
        if match and self.released_us is None and self.rows:
            self.released_us = round(float(match.group(1)) * 1e6)
            # The message prints the time rounded; take the period it names.
            self.t0_us = min((r.t_us for r in self.rows),
                             key=lambda t: abs(t - self.released_us))  # type: ignore[operator]
            self.released.set()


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
    setup: bool = False,
) -> Trajectory:
    """Fly ``scenario`` with the vehicle behind ``client``; returns the gathered trajectory.

    With ``setup`` (which implies ``reset``) the simulator is first given the scenario's
    seed, noise, test stand and rate-gyro range (:func:`gcs.flight_setup.setup_simulator`),
    in force from the reset that follows.  With ``reset`` the vehicle is first reset to the
    scenario's initial state (:func:`reset_vehicle`); without, the simulator must not have
    released the vehicle yet (the disturbances count from its release).  The vehicle is put
    in OFFBOARD, with setpoints streamed once per control period in reaction to its state
    (the reference's attitude and thrust at that period; ``hold_height``: the thrust-ignore
    bit, the vertical controller holds the height), sent the disturbances, then armed.
    ``offboard_timeout_s`` sets ``COM_OF_LOSS_T`` first (used in lockstep,
    :data:`LOCKSTEP_OFFBOARD_TIMEOUT_S`).  Every subscription made on ``client`` is undone
    on return, so one client flies many flights.
    """
    rec = FlightTelemetry()
    await client.wait_heartbeat(START_TIMEOUT_S)
    if setup:
        await setup_simulator(client, scenario, seed=seed, noise=noise)
    if reset or setup:
        await reset_vehicle(client, scenario)
    undo = [client.subscribe(("HIL_STATE_QUATERNION", "ATTITUDE_QUATERNION",
                              "BA_CONTROLLER_STATUS", "ACTUATOR_OUTPUT_STATUS"), rec),
            client.subscribe("STATUSTEXT", rec.on_statustext)]
    # In the lockstep gate each step waits for this station's answer: every setpoint and
    # push lands at the step it is meant for, whatever the load (a real-time vehicle, or
    # one another station holds, says no: the flight goes on outside the gate).
    joined = False
    try:
        joined = lockstep and await client.join_lockstep() == mavlink.MAV_RESULT_ACCEPTED
        return await _fly(client, rec, undo, scenario, vehicle, gains, seed=seed, noise=noise,
                          lockstep=lockstep, offboard_timeout_s=offboard_timeout_s)
    finally:
        for u in undo:
            u()
        if joined:
            with contextlib.suppress(LinkTimeout):
                await client.leave_lockstep()


async def _fly(client: GcsClient, rec: FlightTelemetry, undo: list[Any], scenario: Scenario,
               vehicle: Vehicle, gains: Gains, *, seed: int, noise: bool, lockstep: bool,
               offboard_timeout_s: float | None) -> Trajectory:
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
    hover = hover_thrust(vehicle)

    def thrust_at(tau: float) -> float | None:
        """The setpoint's thrust (0..1); None: thrust ignored, the height held."""
        if reference.hold_height(tau):
            return None
        thrust = reference.thrust(tau)
        return hover if thrust is None else thrust

    # a constant setpoint: every other period is enough (the autopilot keeps the last one)
    every_other = reference.is_identity and reference.constant_thrust
    # level at all times: one quaternion, not one from Euler angles per period
    level = reference.quaternion(0.0)
    attitude = (lambda _tau: level) if reference.is_identity else reference.quaternion

    def stream(msg: Any) -> None:
        """One setpoint per control period, reacting to the vehicle's state (OFFBOARD).

        For the next period ``k + 1`` since the release, at ``(k + 1) T`` as ``sitl
        simulate`` times it (not the wire's whole microseconds, which put a step at 1 s a
        microsecond early or late depending on the release period).
        """
        t0 = rec.t0_us
        tau = 0.0 if t0 is None else \
            max(round((msg.time_usec - t0) / period_us) + 1, 0) * vehicle.control_period_s
        if not every_other or len(rec.rows) % 2 == 0:
            client.set_attitude_target(attitude(tau), thrust_at(tau))

    undo.append(client.subscribe("HIL_STATE_QUATERNION", stream))
    await _offboard(client, reference.quaternion(0.0), thrust_at(0.0))
    # Before arming (after the reset's final ACK): the simulator has them before the
    # release, with or without its hold, and schedules them as the release period starts.
    for d in scenario.disturbances:
        start_us, duration_s = release_timing(d, vehicle.control_period_s)
        client.disturbance(d.torque_nm, d.force_n, duration_s=duration_s,
                           start_time_usec=start_us, frame=int(d.frame),
                           time_base=mavlink.BA_DISTURBANCE_TIME_BASE_RELEASE)
    await _arm(client)
    armed_after = len(rec.rows)
    wall0 = time.perf_counter()
    t0_us = await _release_time(rec, armed_after)
    rec.t0_us = t0_us
    k0 = round(t0_us / period_us)
    end_us = round((k0 + round(scenario.duration_s / vehicle.control_period_s)) * period_us)
    stall_s = 5.0 if lockstep else 2.0
    rec.end_us = end_us
    if rec.latest_us >= end_us:
        rec.finished.set()
    progress = Progress()  # on a terminal: simulated time and real-time factor
    # One wait per PROGRESS_TICK_S, not one per state (its timer and wake-up were a tenth
    # of this station's work per step): the telemetry callbacks set ``finished``.
    rows, moved = len(rec.rows), time.perf_counter()
    while True:
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(PROGRESS_TICK_S):  # not wait_for: 3.11's loses a cancel
                await rec.finished.wait()
        if rec.fell_back:
            progress.done()
            raise FlightError(f"the vehicle left OFFBOARD: {rec.fell_back}")
        if rec.gate_lost:  # the flight would go on, but no longer step for step
            progress.done()
            raise FlightError(f"the vehicle dropped this station from its lockstep: "
                              f"{rec.gate_lost}")
        if rec.latest_us >= end_us:
            break
        now = time.perf_counter()
        if len(rec.rows) != rows:
            rows, moved = len(rec.rows), now
        elif now - moved >= stall_s:
            progress.done()
            raise FlightError(f"telemetry stopped at t={rec.latest_us * 1e-6:.3f} s")
        flown_s = (rec.latest_us - t0_us) * 1e-6
        elapsed = now - wall0
        progress.update(f"{scenario.name}: {flown_s:5.1f} of {scenario.duration_s:g} s "
                        f"simulated, {flown_s / elapsed if elapsed > 0 else 0.0:.1f}x real time")
    progress.done()
    wall = time.perf_counter() - wall0
    return _trajectory(rec, scenario, vehicle, gains, t0_us, end_us, seed, noise, wall)


def hover_thrust(vehicle: Vehicle) -> float:
    """``m g`` as a fraction of the maximum thrust (0..1): the autopilot's ``MPC_THR_HOVER``."""
    return min(1.0, vehicle.hover_thrust_n / vehicle.geometry.max_thrust_n)


async def _offboard(client: GcsClient, q0: tuple[float, ...], thrust: float | None) -> None:
    """Stream the first setpoint, then switch to OFFBOARD (as PX4 requires)."""
    deadline = time.monotonic() + ARM_TIMEOUT_S
    while True:
        client.set_attitude_target(q0, thrust)  # arrives before the command (one socket)
        result = await client.command_long(
            mavlink.MAV_CMD_DO_SET_MODE, do_set_mode_params(modes.FlightMode.OFFBOARD))
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        if time.monotonic() > deadline:
            raise FlightError(f"OFFBOARD refused (COMMAND_ACK result {result})")
        await _next(client, "HIL_STATE_QUATERNION")  # the stream has sent another setpoint


async def _arm(client: GcsClient) -> None:
    deadline = time.monotonic() + ARM_TIMEOUT_S
    while True:
        result = await client.arm(True)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            return
        if result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED or time.monotonic() > deadline:
            raise FlightError(f"arming refused (COMMAND_ACK result {result})")
        await _next(client, "ATTITUDE_QUATERNION")  # arming waits for an AHRS sample


async def _next(client: GcsClient, kind: str) -> None:
    """Until the next ``kind`` message (at most :data:`RETRY_WAIT_S`): no fixed sleep."""
    with contextlib.suppress(LinkTimeout):
        await client.wait_message(kind, RETRY_WAIT_S)


async def _release_time(rec: FlightTelemetry, armed_after: int) -> int:
    """Scenario origin: the simulator's release time, else the first state after arming."""
    with contextlib.suppress(TimeoutError):
        async with asyncio.timeout(RELEASE_TIMEOUT_S):
            await rec.released.wait()
    if rec.t0_us is not None:
        return rec.t0_us
    if len(rec.rows) > armed_after:
        return rec.rows[armed_after].t_us
    raise FlightError("no telemetry after arming")


def _trajectory(rec: FlightTelemetry, scenario: Scenario, vehicle: Vehicle, gains: Gains,
                t0_us: int, end_us: int, seed: int, noise: bool, wall_s: float) -> Trajectory:
    import numpy as np

    from sitl.simulation import Trajectory

    rows = [r for r in rec.rows if t0_us <= r.t_us <= end_us and r.gamma is not None]
    period_us = vehicle.control_period_s * 1e6
    if not rows:
        raise FlightError("no complete telemetry rows in the flight")
    # k T since the release in whole microseconds, as the wire carries time: the same for
    # any release period (t_k - t_0 of the rounded times would differ by 1 us with k_0)
    j = [round((r.t_us - t0_us) / period_us) for r in rows]  # periods since the release
    t = np.array([round(k * period_us) for k in j]) * 1e-6
    nan3 = (math.nan,) * 3
    q = np.array([r.q for r in rows])
    q_ref = np.array([scenario.reference.quaternion(tt) for tt in t])
    n = len(rows)
    dist = np.zeros((n, 3))
    for d in scenario.disturbances:  # in body axes, as sitl simulate records it
        acting = d.periods(vehicle.control_period_s)  # what was flown (release_timing)
        active = np.flatnonzero([k in acting for k in j])
        if d.frame is Frame.BODY:
            dist[active] += np.array(d.torque_nm)
        else:
            for i in active:
                dist[i] += quat.ned_to_body(q[i], d.torque_nm)
    gamma = _at_bound(np.array([r.gamma for r in rows]), gains.gamma_max_nm)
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


def _at_bound(gamma_nm: np.ndarray, gamma_max_nm: tuple[float, ...]) -> np.ndarray:
    """The law's command as the law gave it: a saturated one is exactly +-gamma_max.

    BA_CONTROLLER_STATUS carries float32: a command at its bound (0.15 N m) arrives as
    float32(0.15) = 0.15000000596, above the bound; it is read back as the bound (a
    command beyond it by one float32 step or more stays as received).
    """
    import numpy as np

    bound = np.array(gamma_max_nm)
    wire = bound.astype(np.float32).astype(np.float64)
    at = np.abs(gamma_nm) == wire
    return np.where(at, np.sign(gamma_nm) * bound, gamma_nm)
