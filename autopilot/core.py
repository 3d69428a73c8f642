"""The vehicle's core: its parameters, modes, state, law and timing, with no I/O.

One :class:`FlightCore` per vehicle.  It is what the services change and what the control
step runs on; the process (:mod:`autopilot.app`) wires it to sockets, timers and the log.
Time comes from the injected clock: the samples' time in lockstep
(:class:`~autopilot.clock.SampleClock`), the wall clock otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from airframe.vehicle import Vehicle
from autopilot.clock import Clock
from autopilot.controller import AttitudeController, ControlOutput
from autopilot.gain_params import ATT_GAIN_NAMES, SIGN_SEL
from autopilot.law import BoundedLaw
from autopilot.manual import YAW_RATE_MARGIN, ManualConfig
from autopilot.modes import FlightMode, ModeManager
from autopilot.params import ParamStore
from autopilot.perf import LoopTiming
from autopilot.state import VehicleState
from autopilot.step import StepConfig, control_step
from autopilot.target import AttitudeTarget
from autopilot.vertical import VerticalConfig

STEP_PARAMS = frozenset({
    "MPC_THR_HOVER", "MPC_Z_P", "MPC_Z_VEL_P_ACC", "MPC_Z_VEL_I_ACC", "MPC_Z_VEL_D_ACC",
    "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_THR_MIN", "MPC_THR_MAX", "MPC_HOLD_DZ",
    "MPC_LAND_SPEED", "MPC_MAN_TILT_MAX", "MPC_MAN_Y_MAX", "COM_RC_LOSS_T", "ATT_RHO_Z"})
"""The parameters of :class:`~autopilot.step.StepConfig`: a change rebuilds it (ATT_RHO_Z:
the sticks' yaw rate stays below the law's slew limit, :data:`autopilot.manual.YAW_RATE_MARGIN`)."""


RESET_TIMEOUT_US = 5_000_000
"""A reset the simulator has not answered within this (autopilot time) is FAILED."""


@dataclass(slots=True)
class PendingReset:
    """A MAV_CMD_BA_SIM_RESET forwarded to the simulator, not yet ACKed to its sender."""

    command: int
    requester: tuple[int, int]
    """System and component id of the sender (the COMMAND_ACK's target)."""
    deadline_us: int
    sim_accepted: bool = False
    """The simulator ACKed ACCEPTED: the ACK goes out with its next AHRS sample."""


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
        self.pending_reset: PendingReset | None = None
        self.pending_setup: PendingReset | None = None
        """A MAV_CMD_BA_SIM_SETUP forwarded to the simulator, not yet ACKed."""
        self.pending_failure: PendingReset | None = None
        """A MAV_CMD_INJECT_FAILURE forwarded to the simulator, not yet ACKed
        (:mod:`autopilot.services.failure_injection`)."""
        self.sim_system_id: int | None = None
        """The simulator's system id, as its HIL messages carry it (None before one)."""
        self.step_config = self._step_config()
        self.on_reset: list[Callable[[], None]] = []
        """Called by :meth:`reset_flight` (a service's own state, e.g. RC overrides)."""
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
        return control_step(self.state, self.modes, self.controller, now, self.step_config)

    def _step_config(self) -> StepConfig:
        """The step's parameters; ``MPC_THR_MAX`` below ``MPC_THR_MIN`` reads as the min."""
        v = self.params.value
        hover = float(v("MPC_THR_HOVER"))
        thr_min = float(v("MPC_THR_MIN"))
        thr_max = max(float(v("MPC_THR_MAX")), thr_min)
        up, dn = float(v("MPC_Z_VEL_MAX_UP")), float(v("MPC_Z_VEL_MAX_DN"))
        g = self.vehicle.gravity_m_s2
        vertical = VerticalConfig(
            z_p=float(v("MPC_Z_P")), vel_p_acc=float(v("MPC_Z_VEL_P_ACC")),
            vel_i_acc=float(v("MPC_Z_VEL_I_ACC")), vel_d_acc=float(v("MPC_Z_VEL_D_ACC")),
            vel_max_up_m_s=up, vel_max_dn_m_s=dn, thr_min=thr_min, thr_max=thr_max,
            hover_thrust=hover, gravity_m_s2=g)
        manual = ManualConfig(
            tilt_max_deg=float(v("MPC_MAN_TILT_MAX")),
            yaw_rate_max_deg_s=float(v("MPC_MAN_Y_MAX")), hover_thrust=hover,
            z_vel_max_up_m_s=up, z_vel_max_dn_m_s=dn, hold_dz=float(v("MPC_HOLD_DZ")),
            thrust_min=thr_min, thrust_max=thr_max,
            yaw_rate_limit_deg_s=YAW_RATE_MARGIN * math.degrees(self.params.gains().rho_rad_s[2]))
        return StepConfig(hover, self.max_thrust_n, self.vehicle.mass_kg, g, self.period_s,
                          vertical, manual, round(float(v("COM_RC_LOSS_T")) * 1e6),
                          min(float(v("MPC_LAND_SPEED")), dn))

    def reset_flight(self) -> None:
        """Back to the start of a flight (MAV_CMD_BA_SIM_RESET).

        Disarmed, STABILIZED, no offboard target, setpoint time, sticks, height estimate
        or vertical integrator.
        """
        st = self.state
        st.armed = False
        st.commands = (0.0, 0.0, 0.0, 0.0)
        self.modes.mode = FlightMode.STABILIZED
        st.target = AttitudeTarget(thrust=self.hover_thrust)
        st.last_setpoint_us = None
        st.thrust_ignore = False
        st.sticks = st.sticks_us = st.rc_lost_us = None
        self.modes.intended = None
        self.reset_estimates()
        for hook in self.on_reset:
            hook()

    def forget_times(self) -> None:
        """The clock starts again (a new simulator in lockstep): drop what is timed by it.

        The setpoint and stick times, the stick-loss timer, the estimates and the land
        detector; the reference and arming stay.
        """
        st = self.state
        st.last_setpoint_us = None
        st.sticks = st.sticks_us = st.rc_lost_us = None
        self.reset_estimates()

    def reset_estimates(self) -> None:
        """Forget the height estimate, the vertical controller and the land detector.

        At a reset, and again when the simulator accepts it: a sample of the old state may
        arrive between the two, and the new state's first baro sample must start the filter.
        """
        st = self.state
        fresh = VehicleState(target=st.target)
        st.height, st.height_valid, st.baro_height_m = fresh.height, False, None
        st.vertical, st.vertical_active, st.vertical_key = fresh.vertical, False, ""
        st.land = fresh.land

    def _param_changed(self, name: str, value: float) -> None:
        if name in ATT_GAIN_NAMES or name == SIGN_SEL:
            self.law = BoundedLaw(self.params.gains(), sign_selection=self.params.sign_selection)
            self.controller = AttitudeController(self.law, self.vehicle.geometry)
        elif name == "COM_OF_LOSS_T":
            self.modes.set_offboard_timeout_s(float(value))
        if name in STEP_PARAMS:
            self.step_config = self._step_config()
