"""What the autopilot knows at an instant: the latest AHRS sample, arming, references.

Plain data (no I/O, no clock): the control step (:mod:`autopilot.step`) and the services
(:mod:`autopilot.services`) read and change it; the process (:mod:`autopilot.app`) owns
one instance per vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from autopilot import quaternion as quat
from autopilot.altitude import HeightEstimate
from autopilot.controller import ControlOutput
from autopilot.land_detector import LandDetector
from autopilot.manual import Sticks
from autopilot.target import AttitudeTarget
from autopilot.vertical import VerticalState

ZERO4 = (0.0, 0.0, 0.0, 0.0)


@dataclass(slots=True)
class Sample:
    """The latest AHRS sample and the simulated time it was taken at."""

    q: quat.Quat = quat.IDENTITY
    omega_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    sim_time_us: int = 0
    received_us: int | None = None
    """Autopilot time of its arrival; None before the first sample."""


ROTOR_NAMES = tuple(f"ROT{i}_RAD_S" for i in range(1, 5))
"""NAMED_VALUE_FLOAT names of the simulator's rotor speeds (rad/s), in the vehicle's motor
order (rotors 1 front, 2 left, 3 rear, 4 right; :func:`sitl.hil_messages.rotor_speed_payloads`)."""
_ROTOR_INDEX = {name: i for i, name in enumerate(ROTOR_NAMES)}
_ALL_ROTORS = (1 << len(ROTOR_NAMES)) - 1


@dataclass(slots=True)
class RotorSpeeds:
    """The simulator's latest rotor speeds, whole: four names of one report (ESC telemetry).

    A report is the four NAMED_VALUE_FLOAT of one ``time_boot_ms``; it replaces the last one
    once all four arrived (:meth:`take`).
    """

    speeds_rad_s: tuple[float, ...] | None = None
    """Rotors 1..4 (rad/s); None before the first whole report."""
    sim_time_ms: int = 0
    """The report's own time (``time_boot_ms``, simulated)."""
    received_us: int | None = None
    """Autopilot time of its arrival; None before the first report."""
    counter: int = 0
    """Reports received (uint16, wraps): ESC_INFO's ``counter``."""
    pending: list[float] = field(default_factory=lambda: [0.0] * len(ROTOR_NAMES))
    pending_ms: int = -1
    pending_seen: int = 0
    """Bit i: rotor i of the report of ``pending_ms`` has arrived."""

    def take(self, name: str, time_boot_ms: int, value: float, now_us: int) -> bool:
        """One NAMED_VALUE_FLOAT; True when it completed a report (now the latest).

        Names other than :data:`ROTOR_NAMES` are ignored; a name of a newer report drops
        the incomplete one before it.
        """
        i = _ROTOR_INDEX.get(name)
        if i is None:
            return False
        if time_boot_ms != self.pending_ms:
            self.pending_ms, self.pending_seen = time_boot_ms, 0
        self.pending[i] = value
        self.pending_seen |= 1 << i
        if self.pending_seen != _ALL_ROTORS:
            return False
        self.speeds_rad_s = tuple(self.pending)
        self.sim_time_ms, self.received_us = time_boot_ms, now_us
        self.counter = (self.counter + 1) % 2**16
        self.pending_seen = 0
        return True


@dataclass(slots=True)
class VehicleState:
    """The vehicle's state between control steps (times in autopilot us)."""

    target: AttitudeTarget
    """The offboard reference (SET_ATTITUDE_TARGET), float32-exact as logged."""
    armed: bool = False
    fault_watchdog: bool = False
    """True while the AHRS samples are missing (the watchdog of :mod:`autopilot.app`)."""
    sim_connected: bool = False
    sample: Sample = field(default_factory=Sample)
    last_setpoint_us: int | None = None
    q_ref: quat.Quat = quat.IDENTITY
    """The attitude the last step tracked."""
    thrust: float = 0.0
    """The collective thrust (0..1) the last step commanded."""
    commands: tuple[float, float, float, float] = ZERO4
    """Motor commands (0..1) last sent to the simulator."""
    last_output: ControlOutput | None = None
    truth: Any = None
    """The simulator's last HIL_STATE_QUATERNION (ground truth, for telemetry on request)."""
    home: tuple[int, int, int] | None = None
    """lat, lon (degE7), alt (mm) of the first ground truth."""
    height: HeightEstimate = field(default_factory=HeightEstimate)
    """The baro height estimator (:mod:`autopilot.altitude`): height and climb, up positive."""
    height_valid: bool = False
    """The height estimate is usable (a baro sample within the timeout), as of the last step."""
    baro_height_m: float | None = None
    """A baro height (HIL_SENSOR) not yet used by a step."""
    baro_time_us: int | None = None
    """That sample's own time (HIL_SENSOR ``time_usec``, simulated)."""
    vertical: VerticalState = field(default_factory=VerticalState)
    """The vertical controller's integrator and locked height (:mod:`autopilot.vertical`)."""
    vertical_active: bool = False
    """The vertical controller made the last step's thrust."""
    vertical_key: str = ""
    """What it did then (the mode's value, ``offboard-hold``): a change restarts it."""
    thrust_ignore: bool = False
    """The last accepted SET_ATTITUDE_TARGET had the thrust-ignore bit: hold the height."""
    land: LandDetector = field(default_factory=LandDetector)
    """The land detector (EXTENDED_SYS_STATE's landed state)."""
    rc_lost_us: int | None = None
    """Autopilot time of the stick loss in force (None: sticks fresh, or never received)."""
    load: float = 0.0
    """CPU time of the last step over the control period."""
    logging: bool | None = None
    """The flight log: None without one, True while it writes, False once it failed."""
    sticks: Sticks | None = None
    """The last stick input (MANUAL_CONTROL or RC_CHANNELS_OVERRIDE); None: none received."""
    sticks_us: int | None = None
    """Autopilot time of the last stick input (for the loss check, ``COM_RC_LOSS_T``)."""
    rotors: RotorSpeeds = field(default_factory=RotorSpeeds)
    """The simulator's latest rotor speeds (ESC_STATUS, ESC_INFO)."""

    @property
    def has_sample(self) -> bool:
        """True once an AHRS sample has arrived."""
        return self.sample.received_us is not None
