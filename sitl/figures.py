"""Paper-style figures of a run (Figures 3-5): angles, rates and torques with their bounds.

:func:`plot_run` takes plain arrays so that any source (an in-process trajectory, a
flight log) can be drawn the same way; :func:`plot_trajectory` draws a
:class:`~sitl.simulation.Trajectory`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from autopilot import quaternion as quat  # noqa: E402
from sitl.metrics import SETTLE_BAND_DEG, euler_error_deg, settle_time_s  # noqa: E402
from sitl.simulation import Model, Trajectory  # noqa: E402

Array = NDArray[np.float64]
_COLOURS = ("tab:blue", "tab:green", "tab:red", "tab:purple")
MARGIN = 0.12
"""Blank space above and below the data, as a fraction of its span."""
IN_VIEW = 1.5
"""A bound is drawn (and the axis stretched to it) when within this multiple of the data's
largest magnitude; farther out it would flatten the curves, so it is named instead."""


def unwrap_deg(angle_deg: Array) -> Array:
    """``angle_deg`` without its jumps of 360 deg (NaN kept), e.g. a yaw through 180."""
    out = np.array(angle_deg, dtype=float)
    ok = np.isfinite(out)
    if ok.any():
        out[ok] = np.degrees(np.unwrap(np.radians(out[ok])))
    return out


def _scale(ax: Any, data: Sequence[Array],
           bounds: Sequence[tuple[str, str, Sequence[float]]], *, unit: str) -> str:
    """Fit ``ax`` to ``data``; draw each bound +-b in view; a note naming those that are not.

    ``bounds``: ``(name, line style, one bound per axis)`` groups.
    """
    values = np.concatenate([np.ravel(d) for d in data])
    values = values[np.isfinite(values)]
    peak = float(np.abs(values).max()) if values.size else 0.0
    lo = float(values.min()) if values.size else 0.0
    hi = float(values.max()) if values.size else 0.0
    notes = []
    for what, style, group in bounds:
        off: list[float] = []
        for i, b in enumerate(group):
            if b <= IN_VIEW * peak or peak == 0.0:
                ax.axhline(b, color=_COLOURS[i], ls=style, lw=0.8)
                ax.axhline(-b, color=_COLOURS[i], ls=style, lw=0.8)
                lo, hi = min(lo, -b), max(hi, b)
            else:
                off.append(b)
        if off:
            notes.append(f"; {what} +-{'/'.join(f'{b:.3g}' for b in off)} {unit} off scale")
    span = hi - lo if hi > lo else max(abs(hi), 1e-9)
    ax.set_ylim(lo - MARGIN * span, hi + MARGIN * span)
    return "".join(notes)


def plot_run(
    t_s: Array,
    euler_deg: Array,
    euler_ref_deg: Array,
    rates_rad_s: Array,
    torque_nm: Array,
    gamma_max_nm: Sequence[float],
    rho_rad_s: Sequence[float],
    *,
    applied_nm: Array | None = None,
    motor_commands: Array | None = None,
    disturbance_intervals: Sequence[tuple[float, float]] = (),
    title: str = "",
    kappa_nm: float | None = None,
    settle_time_s: float | None = None,
    settle_band_deg: float = SETTLE_BAND_DEG,
    gyro_range_deg_s: Sequence[float] | None = None,
) -> Figure:
    """Figure with one panel each for angles, rates, torques (and motors when given).

    Each panel is scaled to its data (:func:`_scale`): the bounds +-rho_i, +-Gamma_bar_i
    and the gyro range are drawn when in view and named as off scale otherwise.  Yaw is
    unwrapped, in the turn that ends at the reference (a vehicle that turned a full turn
    to its heading starts 360 deg off).  With ``settle_time_s`` the settle band (reference
    +-``settle_band_deg``, the band of the ``settle_time_euler_s`` summary key) is shaded
    and the settle time marked; ``kappa_nm`` and rho go in the title.
    """
    panels = 4 if motor_commands is not None else 3
    fig, axes = plt.subplots(panels, 1, sharex=True, figsize=(9.0, 2.6 * panels))
    ax_ang, ax_rate, ax_tq = axes[0], axes[1], axes[2]
    names = ("phi (roll)", "theta (pitch)", "psi (yaw)")
    euler = np.array(euler_deg, dtype=float)
    euler_ref = np.array(euler_ref_deg, dtype=float)
    euler_ref[:, 2] = unwrap_deg(euler_ref[:, 2])
    yaw = unwrap_deg(euler[:, 2])  # continuous, and ending in the turn of the reference
    ends = np.isfinite(yaw) & np.isfinite(euler_ref[:, 2])
    if ends.any():
        last = np.flatnonzero(ends)[-1]
        yaw -= 360.0 * np.round((yaw[last] - euler_ref[last, 2]) / 360.0)
    euler[:, 2] = yaw
    rates_deg_s = np.degrees(rates_rad_s)
    for i in range(3):
        ax_ang.plot(t_s, euler[:, i], color=_COLOURS[i], label=names[i])
        ax_ang.plot(t_s, euler_ref[:, i], color=_COLOURS[i], ls=":", lw=1.0)
        if settle_time_s is not None:
            ax_ang.fill_between(t_s, euler_ref[:, i] - settle_band_deg,
                                euler_ref[:, i] + settle_band_deg, color=_COLOURS[i],
                                alpha=0.08, lw=0)
        ax_rate.plot(t_s, rates_deg_s[:, i], color=_COLOURS[i], label=f"omega_{i + 1}")
        ax_tq.plot(t_s, torque_nm[:, i], color=_COLOURS[i], label=f"Gamma_{i + 1}")
        if applied_nm is not None:
            ax_tq.plot(t_s, applied_nm[:, i], color=_COLOURS[i], ls=":", lw=1.0)
    if settle_time_s is not None:
        for ax in axes:
            ax.axvline(settle_time_s, color="black", ls="-.", lw=0.8)
    gains = ""
    if kappa_nm is not None:
        gains = (f"kappa {kappa_nm:.4g} N m, rho "
                 f"{'/'.join(f'{r:.3g}' for r in rho_rad_s)} rad/s")
    settled = "" if settle_time_s is None else \
        f"; settled (+-{settle_band_deg:g} deg) at {settle_time_s:.3f} s"
    head = title or "Attitude"
    ax_ang.set_title(f"{head}{' | ' + gains if gains else ''}\n(dotted: reference{settled})",
                     fontsize=9)
    ax_ang.set_ylabel("Angle (deg)")
    rate_bounds = [("rho", "--", [float(np.degrees(r)) for r in rho_rad_s])]
    if gyro_range_deg_s is not None:
        rate_bounds.append(("gyro range", "-.", list(gyro_range_deg_s)))
    rate_note = _scale(ax_rate, [rates_deg_s], rate_bounds, unit="deg/s")
    ax_rate.set_ylabel("Rate (deg/s)")
    ax_rate.set_title("Body rates (dashed: +-rho_i, the slew-rate limits"
                      + ("; dash-dot: gyro range" if gyro_range_deg_s is not None else "")
                      + f"{rate_note})", fontsize=9)
    tq_data = [torque_nm] if applied_nm is None else [torque_nm, applied_nm]
    tq_note = _scale(ax_tq, tq_data, [("Gamma_bar", "--", list(gamma_max_nm))], unit="N m")
    ax_tq.set_ylabel("Torque (N m)")
    ax_tq.set_title("Control torque (dashed: bounds Gamma_bar_i"
                    + ("; dotted: delivered" if applied_nm is not None else "")
                    + f"{tq_note})", fontsize=9)
    if motor_commands is not None:
        ax_m = axes[3]
        for i in range(motor_commands.shape[1]):
            ax_m.plot(t_s, motor_commands[:, i], color=_COLOURS[i], label=f"motor {i + 1}")
        ax_m.set_ylabel("Command (0..1)")
        ax_m.set_ylim(-0.05, 1.05)
        ax_m.set_title("Motor commands (normalised rotor speed)", fontsize=9)
    for ax in axes:
        for start, end in disturbance_intervals:
            ax.axvspan(start, end, color="orange", alpha=0.25, lw=0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1].set_xlabel("Time (s)")
    fig.tight_layout()
    return fig


def plot_trajectory(traj: Trajectory, path: str | Path) -> Figure:
    """Draw a :class:`~sitl.simulation.Trajectory` to a PNG file and return the figure."""
    gains = traj.law.gains
    quad = traj.model is Model.QUADROTOR
    fig = plot_run(
        traj.t_s,
        np.degrees(quat.to_euler_zyx(traj.q)),
        np.degrees(quat.to_euler_zyx(traj.q_ref)),
        traj.omega_rad_s,
        traj.gamma_nm,
        gains.gamma_max_nm,
        gains.rho_rad_s,
        applied_nm=traj.applied_nm if quad and np.isfinite(traj.applied_nm).any() else None,
        motor_commands=traj.motor_commands if quad else None,
        disturbance_intervals=[(d.start_s, d.start_s + d.duration_s)
                               for d in traj.scenario.disturbances],
        title=f"{traj.scenario.name} ({traj.model}, {type(traj.law).__name__})",
        kappa_nm=gains.kappa,
        settle_time_s=settle_time_s(traj.t_s, np.abs(euler_error_deg(
            traj.q, traj.q_ref)).max(axis=1) > SETTLE_BAND_DEG),
        gyro_range_deg_s=traj.scenario.rate_range_deg_s,
    )
    fig.savefig(path, dpi=110)
    return fig
