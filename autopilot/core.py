"""The vehicle's core: its parameters, modes, state, law and timing, with no I/O.

One :class:`FlightCore` per vehicle.  It is what the services change and what the control
step runs on; the process (:mod:`autopilot.app`) wires it to sockets, timers and the log.
Time comes from the injected clock: the samples' time in lockstep
(:class:`~autopilot.clock.SampleClock`), the wall clock otherwise.
"""

from __future__ import annotations

from airframe.vehicle import Vehicle
from autopilot.clock import Clock
from autopilot.controller import AttitudeController, ControlOutput
from autopilot.gain_params import ATT_GAIN_NAMES, SIGN_SEL
from autopilot.law import BoundedLaw
from autopilot.modes import FlightMode, ModeManager
from autopilot.params import ParamStore
from autopilot.perf import LoopTiming
from autopilot.state import VehicleState
from autopilot.step import control_step
from autopilot.target import AttitudeTarget


class FlightCore:
    """Parameters, modes, state, law and loop timing of one vehicle."""

    def __init__(self, vehicle: Vehicle, params: ParamStore, clock: Clock, *,
                 system_id: int, component_id: int, lockstep: bool) -> None:
        self.vehicle = vehicle
        self.params = params
        self.clock = clock
        self.system_id = system_id
        self.component_id = component_id
        self.lockstep = lockstep
        self.period_s = vehicle.control_period_s
        self.max_thrust_n = vehicle.geometry.max_thrust_n
        self.timing = LoopTiming(self.period_s)
        self.modes = ModeManager()
        self.modes.set_offboard_timeout_s(float(params.value("COM_OF_LOSS_T")))
        self.state = VehicleState(target=AttitudeTarget(thrust=self.hover_thrust))
        self.state.thrust = self.hover_thrust
        self.law = BoundedLaw(params.gains(), sign_selection=params.sign_selection)
        self.controller = AttitudeController(self.law, vehicle.geometry)
        params.on_change(self._param_changed)

    @property
    def hover_thrust(self) -> float:
        """Normalised hover thrust, ``MPC_THR_HOVER`` (0..1)."""
        return float(self.params.value("MPC_THR_HOVER"))

    @property
    def now_us(self) -> int:
        """Autopilot time (us): simulated in lockstep, wall otherwise."""
        return self.clock.now_us()

    @property
    def time_boot_ms(self) -> int:
        """Autopilot time in ms, as MAVLink's ``time_boot_ms`` (uint32: wraps at 49.7 days)."""
        return (self.now_us // 1000) % 2**32

    @property
    def mode(self) -> FlightMode:
        """Current flight mode."""
        return self.modes.mode

    def for_us(self, msg: object, component: bool = True) -> bool:
        """True when ``msg`` targets this vehicle (system 0 or ours; component 0 or ours)."""
        if getattr(msg, "target_system", 0) not in (0, self.system_id):
            return False
        return not component or getattr(msg, "target_component", 0) in (0, self.component_id)

    def step(self) -> tuple[ControlOutput, str | None]:
        """One control step on the latest sample (:func:`autopilot.step.control_step`)."""
        now = self.now_us
        self.timing.record(now)
        return control_step(self.state, self.modes, self.controller, now,
                            hover_thrust=self.hover_thrust, max_thrust_n=self.max_thrust_n)

    def _param_changed(self, name: str, value: float) -> None:
        if name in ATT_GAIN_NAMES or name == SIGN_SEL:
            self.law = BoundedLaw(self.params.gains(), sign_selection=self.params.sign_selection)
            self.controller = AttitudeController(self.law, self.vehicle.geometry)
        elif name == "COM_OF_LOSS_T":
            self.modes.set_offboard_timeout_s(float(value))
