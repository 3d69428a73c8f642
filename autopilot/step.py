"""The control step: one AHRS sample in, motor commands out (pure: no I/O, no clock).

Per step, at autopilot time ``now_us`` (the sample's time in lockstep):

1. the mode manager's once-per-loop check (OFFBOARD without fresh setpoints falls back to
   STABILIZED, with a text to report);
2. the reference of the mode: the offboard target in OFFBOARD, else level with the held
   heading at the hover thrust (:meth:`~autopilot.modes.ModeManager.reference`);
3. the bounded law of Proposition 1 (44) and the mixer of eq. (42)
   (:class:`~autopilot.controller.AttitudeController`);
4. the motor commands: the mixer's when armed, zero otherwise.

The state's ``q_ref``, ``thrust``, ``commands`` and ``last_output`` are updated; the
caller sends the commands, the telemetry and the log.
"""

from __future__ import annotations

from autopilot.controller import AttitudeController, ControlOutput
from autopilot.modes import ModeManager
from autopilot.state import ZERO4, VehicleState


def control_step(state: VehicleState, modes: ModeManager, controller: AttitudeController,
                 now_us: int, *, hover_thrust: float, max_thrust_n: float
                 ) -> tuple[ControlOutput, str | None]:
    """Run one step on ``state.sample``; returns the law's output and a mode-change text.

    ``hover_thrust`` is ``MPC_THR_HOVER`` (0..1); ``max_thrust_n`` the thrust of all rotors
    at full speed (N), which scales the normalised thrust to the mixer's newtons.
    """
    s = state.sample
    text = modes.tick(now_us, state.last_setpoint_us, s.q)
    q_ref, thrust = modes.reference(state.target.q, state.target.thrust, hover_thrust)
    out = controller.step(s.q, s.omega_rad_s, q_ref, thrust * max_thrust_n)
    state.q_ref, state.thrust = q_ref, thrust
    state.commands = out.motor_commands if state.armed else ZERO4
    state.last_output = out
    return out, text
