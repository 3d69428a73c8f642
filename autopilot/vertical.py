"""The vertical controller: height P, climb-rate PI(D), tilt-compensated thrust (pure).

PX4's cascade (``mc_pos_control``, ``PositionControl::_positionControl`` and
``_velocityControl``), on the vertical axis only, up positive, with PX4's parameter names::

    v_sp = clip(MPC_Z_P (h_sp - h), -MPC_Z_VEL_MAX_DN, MPC_Z_VEL_MAX_UP)        (V1)
    a_sp = MPC_Z_VEL_P_ACC (v_sp - v) + I - MPC_Z_VEL_D_ACC dv/dt                (V2)
    I   += MPC_Z_VEL_I_ACC (v_sp - v) dt      (not while the thrust is saturated
                                               in the direction of the error)    (V3)
    T_up = MPC_THR_HOVER (1 + a_sp / g)       (PX4's hover-thrust scaling)       (V4)
    T    = clip(T_up / max(cos(tilt), cos(TILT_COMP_MAX)), MPC_THR_MIN, MPC_THR_MAX) (V5)

(V5) is the tilt compensation: the collective thrust along the tilted body axis whose
vertical part is ``T_up``, bounded at :data:`TILT_COMP_MAX_DEG`.  Height hold versus
climb-rate command: a non-zero climb command (a stick out of its deadzone, a descent) is
``v_sp`` directly (clipped to the limits) and frees the height setpoint; with a zero
command the vehicle brakes (``v_sp = 0``) and the height is locked once ``|v|`` is below
:data:`LOCK_CLIMB_M_S` (PX4's ``FlightTaskManualAltitude`` locks the same way), or at
once when the caller gives a height to hold (:meth:`VerticalState.holding`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

TILT_COMP_MAX_DEG = 60.0
"""The tilt beyond which (V5) no longer grows (1 / cos 60 deg = 2): the paper's vehicle
(thrust to weight 1.7) cannot hold its height beyond about 54 deg anyway."""
LOCK_CLIMB_M_S = 0.2
"""With a centred stick the height is locked once the climb rate is below this (m/s)."""
_COS_MIN = math.cos(math.radians(TILT_COMP_MAX_DEG))


@dataclass(frozen=True, slots=True)
class VerticalConfig:
    """The vertical gains and limits (PX4 names; see :mod:`autopilot.param_table`)."""

    z_p: float = 1.0                 # MPC_Z_P, (m/s) / m
    vel_p_acc: float = 4.0           # MPC_Z_VEL_P_ACC, (m/s^2) / (m/s)
    vel_i_acc: float = 2.0           # MPC_Z_VEL_I_ACC, (m/s^2) / m
    vel_d_acc: float = 0.0           # MPC_Z_VEL_D_ACC, (m/s^2) / (m/s^2)
    vel_max_up_m_s: float = 3.0      # MPC_Z_VEL_MAX_UP
    vel_max_dn_m_s: float = 1.5      # MPC_Z_VEL_MAX_DN
    thr_min: float = 0.12            # MPC_THR_MIN (0..1)
    thr_max: float = 1.0             # MPC_THR_MAX (0..1)
    hover_thrust: float = 0.5        # MPC_THR_HOVER (0..1)
    gravity_m_s2: float = 9.81


@dataclass(frozen=True, slots=True)
class VerticalState:
    """The controller's memory: the integrator (V3), the locked height, the last climb."""

    integral_m_s2: float = 0.0
    height_sp_m: float | None = None
    last_climb_m_s: float | None = None

    @staticmethod
    def holding(height_m: float) -> VerticalState:
        """A fresh controller holding ``height_m`` at once (OFFBOARD with thrust ignored)."""
        return VerticalState(height_sp_m=height_m)


class VerticalOutput(NamedTuple):
    """One step's result: the collective thrust (0..1) and the setpoints behind it."""

    thrust: float
    climb_sp_m_s: float
    accel_sp_m_s2: float
    saturated: bool


def cos_tilt(q: tuple[float, float, float, float]) -> float:
    """Cosine of the tilt of the body z axis from the vertical: ``C(q)^T e3 . e3``."""
    q0, q1, q2, q3 = q
    return q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3


def tilt_compensated(thrust_up: float, cos_tilt_: float) -> float:
    """(V5) before the clip: the collective thrust whose vertical part is ``thrust_up``."""
    c = cos_tilt_ if math.isfinite(cos_tilt_) else 1.0
    return thrust_up / max(c, _COS_MIN)


def vertical_step(state: VerticalState, cfg: VerticalConfig, *, climb_cmd_m_s: float,
                  height_m: float, climb_m_s: float, cos_tilt_: float, dt_s: float
                  ) -> tuple[VerticalState, VerticalOutput]:
    """One step of (V1)-(V5); ``climb_cmd_m_s`` 0 holds the height, else is the climb rate."""
    cmd = climb_cmd_m_s if math.isfinite(climb_cmd_m_s) else 0.0
    height_sp = state.height_sp_m
    if cmd != 0.0:
        height_sp = None
        v_sp = cmd
    elif height_sp is None:
        v_sp = 0.0
        if abs(climb_m_s) < LOCK_CLIMB_M_S:
            height_sp = height_m
    else:
        v_sp = cfg.z_p * (height_sp - height_m)
    v_sp = min(max(v_sp, -cfg.vel_max_dn_m_s), cfg.vel_max_up_m_s)
    err = v_sp - climb_m_s
    dv = 0.0 if state.last_climb_m_s is None or dt_s <= 0.0 \
        else (climb_m_s - state.last_climb_m_s) / dt_s
    a_sp = cfg.vel_p_acc * err + state.integral_m_s2 - cfg.vel_d_acc * dv
    g = cfg.gravity_m_s2
    raw = tilt_compensated(cfg.hover_thrust * (1.0 + a_sp / g), cos_tilt_)
    thrust = min(max(raw, cfg.thr_min), cfg.thr_max)
    high, low = raw > cfg.thr_max, raw < cfg.thr_min
    integral = state.integral_m_s2
    if not (high and err > 0.0) and not (low and err < 0.0):
        integral = min(max(integral + cfg.vel_i_acc * err * dt_s, -g), g)
    new = VerticalState(integral, height_sp, climb_m_s)  # every field: no replace() per step
    return new, VerticalOutput(thrust, v_sp, a_sp, high or low)
