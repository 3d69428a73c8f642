"""The control step: one AHRS sample in, motor commands out (pure: no I/O, no clock).

Per step, at autopilot time ``now_us`` (the sample's time in lockstep):

1. the height estimator (:mod:`autopilot.altitude`): predicted with the thrust model of
   the last step (armed only), corrected by a baro height that arrived since the last
   step (``state.baro_height_m``, from HIL_SENSOR);
2. the mode manager's once-per-loop check (OFFBOARD without fresh setpoints, ALTCTL
   without a height estimate fall back to STABILIZED, with a text to report);
3. the sticks (:mod:`autopilot.manual`) in STABILIZED and ALTCTL while fresh (younger than
   ``COM_RC_LOSS_T``); their loss and regain (texts), the hold then the descent after
   :data:`~autopilot.modes.RC_LOSS_LAND_DELAY_S`;
4. the reference of the mode (see :mod:`autopilot.modes`): the attitude of the offboard
   target, of the sticks, or level with the held heading; the thrust of the target, of
   the throttle stick, of the vertical controller (:mod:`autopilot.vertical`: ALTCTL,
   HOLD, OFFBOARD with the thrust-ignore bit, a stick loss; armed and with a height
   estimate only; landed on the home ground, ``MPC_THR_MIN`` until a climb is asked for,
   as PX4's takeoff state machine keeps a landed vehicle at idle), or ``MPC_THR_HOVER``;
5. the bounded law of Proposition 1 (44) and the mixer of eq. (42)
   (:class:`~autopilot.controller.AttitudeController`);
6. the motor commands: the mixer's when armed, zero otherwise; the land detector.

The state's ``q_ref``, ``thrust``, ``commands``, ``last_output``, height, vertical and land
fields are updated; the caller sends the commands, the telemetry and the log.
"""

from __future__ import annotations

from typing import NamedTuple

from autopilot.altitude import GROUND_MARGIN_M, model_accel_up_m_s2
from autopilot.controller import AttitudeController, ControlOutput
from autopilot.land_detector import ON_GROUND
from autopilot.manual import ManualConfig, Sticks, manual_setpoint, sticks_fresh
from autopilot.modes import RC_LOSS_LAND_DELAY_S, FlightMode, ModeManager
from autopilot.state import ZERO4, VehicleState
from autopilot.vertical import (
    VerticalConfig,
    VerticalState,
    cos_tilt,
    tilt_compensated,
    vertical_step,
)

_STICK_MODES = (FlightMode.STABILIZED, FlightMode.ALTCTL)


class StepConfig(NamedTuple):
    """What the step reads from the parameters and the airframe (rebuilt on a change)."""

    hover_thrust: float         # MPC_THR_HOVER (0..1)
    max_thrust_n: float         # all rotors at full speed (N): scales thrust to newtons
    mass_kg: float
    gravity_m_s2: float
    period_s: float             # the control period: dt of the estimator and the sticks
    vertical: VerticalConfig
    manual: ManualConfig
    rc_loss_us: int             # COM_RC_LOSS_T
    land_speed_m_s: float       # MPC_LAND_SPEED


def control_step(state: VehicleState, modes: ModeManager, controller: AttitudeController,
                 now_us: int, cfg: StepConfig) -> tuple[ControlOutput, str | None]:
    """Run one step on ``state.sample``; returns the law's output and a text to report."""
    s = state.sample
    st = state
    texts: list[str] = []
    _estimate(st, now_us, cfg)
    text = modes.tick(now_us, st.last_setpoint_us, s.q, height_valid=st.height_valid)
    if text:
        texts.append(text)
    mode = modes.mode
    sticks = _fresh_sticks(st, now_us, cfg, mode, texts)
    lost_for_s = None if st.rc_lost_us is None else (now_us - st.rc_lost_us) / 1e6
    landing = lost_for_s is not None and lost_for_s >= RC_LOSS_LAND_DELAY_S
    q_ref = modes.hold_q
    thrust = cfg.hover_thrust
    climb_cmd: float | None = None  # None: no vertical control
    vertical_key = mode.value
    if mode is FlightMode.OFFBOARD:
        q_ref = st.target.q
        if st.thrust_ignore:
            climb_cmd, vertical_key = 0.0, "offboard-hold"
        else:
            thrust = st.target.thrust
    elif sticks is not None:
        sp = manual_setpoint(sticks, modes.yaw_sp_rad, cfg.period_s, cfg.manual)
        modes.hold_heading(sp.yaw_sp_rad)
        q_ref = sp.q_ref
        if mode is FlightMode.ALTCTL:
            climb_cmd = sp.climb_rate_m_s
        else:
            thrust = sp.thrust
    elif mode is FlightMode.ALTCTL or mode is FlightMode.HOLD or st.rc_lost_us is not None:
        climb_cmd = -cfg.land_speed_m_s if landing else 0.0
    idle = (climb_cmd is not None and climb_cmd <= 0.0 and mode is not FlightMode.OFFBOARD
            and st.land.state == ON_GROUND and st.height.height_m <= GROUND_MARGIN_M)
    if idle and st.armed and st.height_valid:
        thrust = cfg.vertical.thr_min  # landed: idle until the stick asks for a climb
        st.vertical_active, st.vertical_key = False, ""
    elif climb_cmd is not None and st.armed and st.height_valid:
        if not st.vertical_active or st.vertical_key != vertical_key:
            h = st.height.height_m
            st.vertical = VerticalState.holding(h) if vertical_key == "offboard-hold" \
                else VerticalState()
        st.vertical, v_out = vertical_step(
            st.vertical, cfg.vertical, climb_cmd_m_s=climb_cmd, height_m=st.height.height_m,
            climb_m_s=st.height.climb_m_s, cos_tilt_=cos_tilt(s.q), dt_s=cfg.period_s)
        thrust = v_out.thrust
        st.vertical_active, st.vertical_key = True, vertical_key
    else:
        if climb_cmd is not None and st.thrust_ignore and mode is FlightMode.OFFBOARD:
            thrust = _hover_tilted(cfg, s.q)  # no height estimate: open loop
        st.vertical_active, st.vertical_key = False, ""
    out = controller.step(s.q, s.omega_rad_s, q_ref, thrust * cfg.max_thrust_n)
    st.q_ref, st.thrust = q_ref, thrust
    st.land = st.land.update(now_us, valid=st.height_valid, armed=st.armed, thrust=thrust,
                             height_m=st.height.height_m, climb_m_s=st.height.climb_m_s,
                             thr_min=cfg.vertical.thr_min, hover_thrust=cfg.hover_thrust,
                             landing=landing)
    if landing and st.armed and st.land.state == ON_GROUND:
        st.armed = False  # PX4's COM_DISARM_LAND after a failsafe landing
        texts.append("landed after the stick loss: disarmed")
    st.commands = out.motor_commands if st.armed else ZERO4
    st.last_output = out
    return out, "; ".join(texts) if texts else None


def _estimate(st: VehicleState, now_us: int, cfg: StepConfig) -> None:
    """Item 1: the estimator's step on the model acceleration and a pending baro height."""
    accel = None
    if st.armed and st.last_output is not None:
        accel = model_accel_up_m_s2(st.last_output.allocation.thrust_n, cos_tilt(st.sample.q),
                                    cfg.mass_kg, cfg.gravity_m_s2)
        if st.height.height_m <= GROUND_MARGIN_M:
            accel = max(accel, 0.0)  # the ground holds the vehicle up, the model cannot see it
    baro, st.baro_height_m = st.baro_height_m, None
    st.height = st.height.update(cfg.period_s, accel, baro, now_us, st.baro_time_us)
    st.height_valid = st.height.valid(now_us)


def _fresh_sticks(st: VehicleState, now_us: int, cfg: StepConfig, mode: FlightMode,
                  texts: list[str]) -> Sticks | None:
    """Item 3: the sticks if fresh in a stick mode; the loss and regain texts."""
    if mode not in _STICK_MODES or st.sticks is None or st.sticks_us is None:
        st.rc_lost_us = None
        return None
    fresh = sticks_fresh(st.sticks_us, now_us, cfg.rc_loss_us / 1e6)
    if fresh and st.rc_lost_us is not None:
        st.rc_lost_us = None
        texts.append("manual control regained")
    elif not st.armed:
        st.rc_lost_us = None  # a failsafe of the flight: none on the ground, disarmed
    elif not fresh and st.rc_lost_us is None:
        st.rc_lost_us = now_us
        texts.append(f"manual control lost: level, height held; descent in "
                     f"{RC_LOSS_LAND_DELAY_S:g} s")
    return st.sticks if fresh else None


def _hover_tilted(cfg: StepConfig, q: tuple[float, float, float, float]) -> float:
    """MPC_THR_HOVER tilt-compensated (V5), for a thrust-ignore hold without a height."""
    v = cfg.vertical
    return min(max(tilt_compensated(cfg.hover_thrust, cos_tilt(q)), v.thr_min), v.thr_max)
