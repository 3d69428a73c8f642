"""The JSON summary of a run: settling times, errors, torque and rate extremes, timing."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autopilot import quaternion as quat
from sitl.simulation import Trajectory

SETTLE_BAND_DEG = 5.0
_BOUND_TOL = 1e-9


def geodesic_error_deg(q: NDArray[np.float64], q_ref: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angle of the error quaternion (7) between each attitude and its reference (deg)."""
    return np.degrees(quat.geodesic_angle_rad(quat.error_batch(q, q_ref)))


def euler_error_deg(q: NDArray[np.float64], q_ref: NDArray[np.float64]) -> NDArray[np.float64]:
    """ZYX Euler angles of ``q`` minus those of ``q_ref``, wrapped to [-180, 180) (deg)."""
    diff = np.degrees(quat.to_euler_zyx(q) - quat.to_euler_zyx(q_ref))
    return (diff + 180.0) % 360.0 - 180.0


def settle_time_s(t_s: NDArray[np.float64], outside: NDArray[np.bool_]) -> float | None:
    """First time after which ``outside`` stays False to the end; None if never."""
    idx = np.flatnonzero(outside)
    if idx.size == 0:
        return float(t_s[0])
    last = int(idx[-1])
    return None if last + 1 >= len(t_s) else float(t_s[last + 1])


def _vec(a: NDArray[np.float64]) -> list[float]:
    return [float(x) for x in a]


def summarize(traj: Trajectory) -> dict[str, Any]:
    """Summary of a run; keys documented in the README (units in the names)."""
    gains = traj.law.gains
    gmax = np.array(gains.gamma_max_nm)
    rho = np.array(gains.rho_rad_s)
    geo = geodesic_error_deg(traj.q, traj.q_ref)
    eul = euler_error_deg(traj.q, traj.q_ref)
    band = SETTLE_BAND_DEG
    max_rate = np.abs(traj.omega_rad_s).max(axis=0)
    violations = int(np.count_nonzero(np.abs(traj.gamma_nm) > gmax + _BOUND_TOL))
    sim_time = traj.sim_time_s
    wall = traj.wall_time_s
    return {
        "scenario": traj.scenario.name,
        "model": str(traj.model),
        "law": type(traj.law).__name__,
        "sign_selection": traj.law.sign_selection,
        "seed": traj.seed,
        "noise": traj.noise,
        "kappa": gains.kappa,
        "rho_rad_s": list(gains.rho_rad_s),
        "gamma_max_nm": list(gains.gamma_max_nm),
        "control_rate_hz": traj.vehicle.ahrs.rate_hz,
        "settle_time_s": settle_time_s(traj.t_s, geo > band),
        "settle_time_euler_s": settle_time_s(traj.t_s, np.abs(eul).max(axis=1) > band),
        "final_error_deg": float(geo[-1]),
        "final_euler_error_deg": _vec(eul[-1]),
        "max_error_deg": float(geo.max()),
        "max_abs_torque_nm": _vec(np.abs(traj.gamma_nm).max(axis=0)),
        "max_abs_demand_nm": _vec(np.nan_to_num(np.abs(traj.demand_nm), nan=0.0).max(axis=0)),
        # None when the delivered torque is not known (a flight seen from its telemetry).
        "max_abs_applied_torque_nm": _vec(np.abs(traj.applied_nm).max(axis=0))
        if np.isfinite(traj.applied_nm).all() else None,
        "saturated_fraction": _vec((np.abs(traj.gamma_nm) >= gmax - _BOUND_TOL).mean(axis=0)),
        "torque_bound_violations": violations,
        "max_abs_rate_rad_s": _vec(max_rate),
        "max_rate_over_rho": _vec(max_rate / rho),
        "fault_samples": int(np.count_nonzero(traj.fault)),
        "samples": len(traj.t_s),
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0.0 else math.inf,
    }
