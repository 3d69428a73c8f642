"""What a Monte Carlo run reports: figures reduced chunk by chunk, worst cases, the JSON.

Every figure is a count, a maximum or an order statistic, reduced in any chunk order to
the same value (the JSON of a run does not depend on workers, chunk order or scheduler,
apart from ``wall_time_s`` and ``vehicle_steps_per_s``).

- ``converged_fraction``: geodesic error below 1 deg at every sample of the last second;
- ``settle_time_s``: ``p50``, ``p95``, ``max`` over all cases of the time after which the
  error stays within 5 deg (``sitl simulate``'s ``settle_time_s``; ``null`` when some case
  never settles);
- ``torque_bound_violations``: samples x axes with a commanded ``|Gamma_i| > gamma_max_i``;
- ``max_rate_over_rho``: the largest ``|omega_i| / rho_i`` (Corollary 1);
- ``unwinding_fraction``: cases whose rotation travelled exceeds their initial geodesic
  error by more than 180 deg (the unwinding of Bhat and Bernstein, 2000);
- with a grid: ``grid`` (per-cell converged fraction, height lost, allocation limits) and
  ``roa_max_tilt_deg``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sitl.batch import (
    CONVERGED,
    FINAL_ERROR,
    HEIGHT_LOSS,
    LIMITED,
    RATE1,
    RATE3,
    SETTLE,
    TRAVEL,
    VIOLATIONS,
)
from sitl.montecarlo import ChunkResult, MonteCarloConfig
from sitl.montecarlo_options import MAX_HEIGHT_LOSS_M

Array = NDArray[np.float64]

EQUATIONS = {"bounded": "(26)", "no-sign-selection": "(11)", "unbounded": "(31)"}


def initial_error_deg(q0: Array) -> Array:
    """Geodesic angle ``2 acos|q0|`` of each initial attitude (deg)."""
    return np.degrees(2.0 * np.arccos(np.minimum(np.abs(q0[:, 0]), 1.0)))


def euler_zyx_deg(q: Array) -> tuple[float, float, float]:
    """ZYX Euler angles (deg) of a unit quaternion that map back to it to rounding error.

    :func:`autopilot.quaternion.to_euler_zyx` takes pitch from ``asin``, which loses half
    the digits near +-90 deg (gimbal lock), and roll and yaw from elements that are both
    near zero there.  Here pitch comes from ``atan2(-R31, hypot(R11, R21))``, yaw from
    ``atan2(R21, R11)``, and roll from ``Rz(yaw)^T R``, whose elements are of order one, so
    ``from_euler_deg`` of the result is the attitude again (a worst case near gimbal lock
    replays as flown).
    """
    q0, q1, q2, q3 = (float(x) for x in q)
    r11, r21 = 1.0 - 2.0 * (q2 * q2 + q3 * q3), 2.0 * (q1 * q2 + q0 * q3)
    r31 = 2.0 * (q1 * q3 - q0 * q2)
    r12, r22 = 2.0 * (q1 * q2 - q0 * q3), 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    r13, r23 = 2.0 * (q1 * q3 + q0 * q2), 2.0 * (q2 * q3 - q0 * q1)
    pitch = math.atan2(-r31, math.hypot(r11, r21))
    yaw = math.atan2(r21, r11)
    cy, sy = math.cos(yaw), math.sin(yaw)
    roll = math.atan2(-(-sy * r13 + cy * r23), -sy * r12 + cy * r22)
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def _num(x: float) -> float | None:
    """A float for JSON: ``None`` for infinity or NaN."""
    return float(x) if math.isfinite(x) else None


class Aggregate:
    """The run's figures, updated by :meth:`add` with each chunk in any order."""

    def __init__(self, config: MonteCarloConfig, *, worst: int = 5,
                 max_height_loss_m: float = MAX_HEIGHT_LOSS_M) -> None:
        self.config = config
        self.worst_count = worst
        self.max_height_loss_m = max_height_loss_m
        total = config.total_cases
        self.settle = np.empty(total)
        self.seen = 0
        self.converged = 0
        self.violations = 0
        self.unwinding = 0
        self.limited = 0
        self.rate = np.zeros(3)
        self.final_error = 0.0
        self.height_loss = 0.0
        self.worst: list[tuple[tuple[float, ...], dict[str, Any]]] = []
        cells = config.cells
        self.cell_converged = np.zeros(cells, dtype=np.int64)
        self.cell_ok = np.zeros(cells, dtype=np.int64)
        self.cell_loss = np.zeros(cells)
        self.cell_limited = np.zeros(cells, dtype=np.int64)

    def add(self, chunk: ChunkResult) -> None:
        """Reduce one chunk's figures into the run's."""
        m = chunk.metrics
        n = m.shape[0]
        self.settle[chunk.start:chunk.start + n] = m[:, SETTLE]
        self.seen += n
        conv = m[:, CONVERGED] > 0.5
        self.converged += int(conv.sum())
        self.violations += int(m[:, VIOLATIONS].sum())
        travelled = np.degrees(m[:, TRAVEL])
        self.unwinding += int(np.count_nonzero(travelled > initial_error_deg(chunk.q0) + 180.0))
        self.limited += int(m[:, LIMITED].sum())
        self.rate = np.maximum(self.rate, m[:, RATE1:RATE3 + 1].max(axis=0))
        self.final_error = max(self.final_error, float(m[:, FINAL_ERROR].max()))
        self.height_loss = max(self.height_loss, float(m[:, HEIGHT_LOSS].max()))
        if self.config.grid_step_deg is not None:
            cell = (chunk.start + np.arange(n)) // self.config.cases
            ok = conv & (m[:, HEIGHT_LOSS] <= self.max_height_loss_m)
            np.add.at(self.cell_converged, cell, conv)
            np.add.at(self.cell_ok, cell, ok)
            np.add.at(self.cell_limited, cell, m[:, LIMITED].astype(np.int64))
            np.maximum.at(self.cell_loss, cell, m[:, HEIGHT_LOSS])
        self._merge_worst(chunk)

    def _merge_worst(self, chunk: ChunkResult) -> None:
        m = chunk.metrics
        # Worst first: not converged, then the longest settle, the largest final error.
        order = np.lexsort((np.arange(m.shape[0]), -m[:, FINAL_ERROR], -m[:, SETTLE],
                            m[:, CONVERGED]))[: self.worst_count]
        for i in order:
            case = chunk.start + int(i)
            key = (float(m[i, CONVERGED]), -float(m[i, SETTLE]), -float(m[i, FINAL_ERROR]),
                   float(case))
            self.worst.append((key, self._case(chunk, int(i), case)))
        self.worst.sort(key=lambda item: item[0])
        del self.worst[self.worst_count:]

    def _case(self, chunk: ChunkResult, i: int, case: int) -> dict[str, Any]:
        m = chunk.metrics[i]
        q = chunk.q0[i]
        w = chunk.omega0_rad_s[i]
        euler = euler_zyx_deg(q)
        return {
            "case": case,
            "settle_time_s": _num(m[SETTLE]),
            "converged": bool(m[CONVERGED] > 0.5),
            "final_error_deg": float(m[FINAL_ERROR]),
            "torque_bound_violations": int(m[VIOLATIONS]),
            "max_rate_over_rho": float(m[RATE1:RATE3 + 1].max()),
            "travelled_deg": float(np.degrees(m[TRAVEL])),
            "height_loss_m": float(m[HEIGHT_LOSS]),
            "initial": {"quaternion": [float(x) for x in q],
                        "euler_deg": [float(x) for x in euler],
                        "rates_deg_s": [float(x) for x in np.degrees(w)],
                        "error_deg": float(initial_error_deg(q[None, :])[0])},
        }

    def report(self, wall_time_s: float) -> dict[str, Any]:
        """The JSON summary of the run (keys in the module docstring and the README)."""
        c = self.config
        if self.seen != c.total_cases:
            raise ValueError(f"{self.seen} of {c.total_cases} cases reduced")
        total = c.total_cases
        steps = c.spec.steps
        settle = self.settle
        p5, p50, p95 = np.quantile(settle, [0.05, 0.5, 0.95], method="inverted_cdf")
        out: dict[str, Any] = {
            "model": c.model,
            "law": c.law,
            "equation": EQUATIONS[c.law],
            "cases": total,
            "duration_s": c.duration_s,
            "seed": c.seed,
            "backend": c.backend,
            "chunk_cases": c.chunk_cases,
            "chunks": c.chunks,
            "control_rate_hz": c.vehicle.ahrs.rate_hz,
            "kappa": c.gains.kappa,
            "rho_rad_s": list(c.gains.rho_rad_s),
            "gamma_max_nm": list(c.gains.gamma_max_nm),
            "rates_box_deg_s": [math.degrees(r) for r in c.rates_box_rad_s],
            "converged_fraction": self.converged / total,
            "settle_time_s": {"p5": _num(p5), "p50": _num(p50), "p95": _num(p95),
                              "max": _num(float(settle.max()))},
            "settled_fraction": float(np.count_nonzero(np.isfinite(settle))) / total,
            "torque_bound_violations": self.violations,
            "max_rate_over_rho": float(self.rate.max()),
            "max_rate_over_rho_axes": [float(x) for x in self.rate],
            "unwinding_fraction": self.unwinding / total,
            "max_final_error_deg": self.final_error,
        }
        if c.quadrotor:
            out["max_height_loss_m"] = self.height_loss
            out["limited_fraction"] = self.limited / (total * steps)
        if c.grid_step_deg is not None:
            out.update(self._grid())
        out["vehicle_steps_per_s"] = total * steps / wall_time_s if wall_time_s > 0 else None
        out["wall_time_s"] = wall_time_s
        out["worst_cases"] = [case for _, case in self.worst]
        return out

    def _grid(self) -> dict[str, Any]:
        c = self.config
        roll, pitch = c.grid_axes_deg()
        shape = (pitch.size, roll.size)
        per = c.cases
        rr, pp = np.meshgrid(np.radians(roll), np.radians(pitch))
        tilt = np.degrees(np.arccos(np.clip(np.cos(rr) * np.cos(pp), -1.0, 1.0)))
        ok = (self.cell_ok == per).reshape(shape)
        return {
            "grid": {
                "step_deg": c.grid_step_deg,
                "roll_deg": [float(x) for x in roll],
                "pitch_deg": [float(x) for x in pitch],
                "cases_per_cell": per,
                "max_height_loss_allowed_m": self.max_height_loss_m,
                "tilt_deg": np.round(tilt, 9).tolist(),
                "converged_fraction": (self.cell_converged / per).reshape(shape).tolist(),
                "ok_fraction": (self.cell_ok / per).reshape(shape).tolist(),
                "max_height_loss_m": self.cell_loss.reshape(shape).tolist(),
                "limited_fraction": (self.cell_limited / (per * c.spec.steps))
                .reshape(shape).tolist(),
            },
            "roa_max_tilt_deg": roa_max_tilt_deg(tilt, ok),
        }


def roa_max_tilt_deg(tilt_deg: Array, ok: NDArray[np.bool_]) -> float | None:
    """Largest grid tilt ``t`` such that every cell of tilt ``<= t`` is OK (None if level fails).

    Tilt is the angle between the body z axis and the vertical, ``acos(cos(roll) cos(pitch))``.
    """
    t = np.round(np.asarray(tilt_deg).ravel(), 9)
    good = np.asarray(ok).ravel()
    bad = t[~good]
    limit = bad.min() if bad.size else math.inf
    below = t[t < limit]
    return float(below.max()) if below.size else None
