"""MAV_CMD_INJECT_FAILURE (420): PX4's failure injection, carried out by the simulator.

As PX4 (``failure motor off -i 1`` in its shell, MAVSDK's Failure plugin): param1 the
``FAILURE_UNIT``, param2 the ``FAILURE_TYPE``, param3 the instance (0: all).

- ``SYS_FAILURE_EN`` 0 (the default, PX4's): DENIED and STATUSTEXT ``failure injection
  disabled (SYS_FAILURE_EN 0)``, as PX4's commander answers.
- No simulator link: TEMPORARILY_REJECTED and a STATUSTEXT (the failure is the
  simulator's to carry out); an injection still awaiting the simulator's answer:
  TEMPORARILY_REJECTED.
- Else the command is forwarded to the simulator (target its system id and
  :data:`~mavlink_dialect.constants.SIM_COMPONENT_ID`), which checks and applies it
  (:mod:`sitl.failures`) and answers COMMAND_ACK and STATUSTEXT (``sim: failure injected:
  motor 1 off``; forwarded as any simulator text).  Its result is the one COMMAND_ACK to
  the sender (sent to every ground station, targeted at the sender, as the reset's), or
  FAILED with a STATUSTEXT when there is no answer within :data:`FAILURE_TIMEOUT_US`
  (autopilot time) or the link is lost.  The forwarded command, both ACKs and the texts
  are in the flight log.

The autopilot's reaction to each failure (it has no second attitude or height source):

- Motor OFF, STUCK, SLOW: nothing is detected; the law goes on, its torque within its
  bounds (a commanded torque never exceeds ``ATT_GMAX_*``, Theorem 1, whatever the
  attitude does).  The simulator's rotor speeds (``NAMED_VALUE_FLOAT`` ``ROT1_RAD_S`` ..
  ``ROT4_RAD_S``, :func:`sitl.hil_messages.rotor_speed_payloads`) are forwarded to the
  ground stations as they arrive and streamed as ESC_STATUS rpm, as PX4 shows them
  (ESC_INFO's failure flags stay 0, as PX4's SITL leaves them), next to the commands in
  ACTUATOR_OUTPUT_STATUS / SERVO_OUTPUT_RAW:
  a rotor at 0 rad/s under a non-zero command is the failed one.
- AHRS OFF: no sample for 3 periods is the watchdog's case (:mod:`autopilot.app`): motors
  0, STATUSTEXT CRITICAL ``AHRS: no sample for 3 periods: motors stopped``, HEARTBEAT
  CRITICAL, the AHRS unhealthy in SYS_STATUS, the watchdog bit in BA_CONTROLLER_STATUS;
  cleared with ``AHRS: samples resumed`` after OK.  INTERMITTENT: every sample that comes
  runs a step; three missing in a row trip the watchdog.  STUCK, GARBAGE, WRONG: not
  detectable with one AHRS; the law follows the sample it is given, its torque bounded.
- Baro OFF (or INTERMITTENT with long gaps): the height estimate goes invalid after
  :data:`autopilot.altitude.BARO_TIMEOUT_US` (1 s); ALTCTL falls back to STABILIZED with
  the STATUSTEXT ``height estimate lost (no barometer data): STABILIZED``
  (:mod:`autopilot.modes`); ALTITUDE and VFR_HUD stop.  STUCK, WRONG, GARBAGE: not
  detectable with one barometer; the height hold follows the reading.
"""

from __future__ import annotations

from typing import Any

from autopilot.core import FlightCore, PendingReset
from autopilot.services.effects import Effect, Text, ToSim
from mavlink_dialect import mavlink as _M

ENABLE_PARAM = "SYS_FAILURE_EN"
FAILURE_TIMEOUT_US = 5_000_000
"""An injection the simulator has not answered within this (autopilot time) is FAILED."""
DISABLED_TEXT = "failure injection disabled (SYS_FAILURE_EN 0)"

Params = tuple[float, float, float, float, float, float, float]


def inject(core: FlightCore, p: Params, sender: tuple[int, int],
           effects: list[Effect]) -> int | None:
    """MAV_CMD_INJECT_FAILURE from ``sender``: a MAV_RESULT now, or None (the ACK comes later).

    Later: :func:`sim_answer` gives the final COMMAND_ACK.
    """
    why = None
    if int(core.params.value(ENABLE_PARAM)) != 1:
        why, result = DISABLED_TEXT, _M.MAV_RESULT_DENIED
    elif not core.state.sim_connected:
        why = "failure injection refused: no simulator link"
        result = _M.MAV_RESULT_TEMPORARILY_REJECTED
    elif core.pending_failure is not None:
        why = "failure injection refused: one is in progress"
        result = _M.MAV_RESULT_TEMPORARILY_REJECTED
    if why is not None:
        effects.append(Text(_M.MAV_SEVERITY_WARNING, why, to_sender=True))
        return result
    core.pending_failure = PendingReset(_M.MAV_CMD_INJECT_FAILURE, sender,
                                        core.now_us + FAILURE_TIMEOUT_US)
    effects.append(ToSim.command(core.sim_system_id, _M.MAV_CMD_INJECT_FAILURE, p))
    return None


def sim_answer(core: FlightCore, msg: Any) -> tuple[Any, str | None] | None:
    """The final COMMAND_ACK of a pending injection (and a text), given a simulator message.

    The simulator's COMMAND_ACK for it gives its result; any message after the deadline
    gives FAILED.  None while nothing is pending or the answer is still awaited.
    """
    pending = core.pending_failure
    if pending is None:
        return None
    text = None
    if msg.get_type() == "COMMAND_ACK" and msg.command == _M.MAV_CMD_INJECT_FAILURE:
        result = msg.result
    elif core.now_us > pending.deadline_us:
        result, text = _M.MAV_RESULT_FAILED, "failure injection failed: no answer from the " \
            "simulator in 5 s"
    else:
        return None
    return finish(core, result), text


def finish(core: FlightCore, result: int) -> Any:
    """End the pending injection: its COMMAND_ACK with ``result``, targeted at the sender."""
    pending = core.pending_failure
    assert pending is not None
    core.pending_failure = None
    return _M.MAVLink_command_ack_message(pending.command, result, 0, 0, *pending.requester)
