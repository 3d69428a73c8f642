"""Paper-style figures of a run (Figures 3-5): angles, rates and torques with their bounds.

:func:`plot_run` takes plain arrays so that any source (an in-process trajectory, a
flight log) can be drawn the same way; :func:`plot_trajectory` draws a
:class:`~sitl.simulation.Trajectory`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from autopilot import quaternion as quat  # noqa: E402
from sitl.simulation import Model, Trajectory  # noqa: E402

Array = NDArray[np.float64]
_COLOURS = ("tab:blue", "tab:green", "tab:red", "tab:purple")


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
) -> Figure:
    """Figure with one panel each for angles, rates, torques (and motors when given)."""
    panels = 4 if motor_commands is not None else 3
    fig, axes = plt.subplots(panels, 1, sharex=True, figsize=(9.0, 2.6 * panels))
    ax_ang, ax_rate, ax_tq = axes[0], axes[1], axes[2]
    names = ("phi (roll)", "theta (pitch)", "psi (yaw)")
    for i in range(3):
        ax_ang.plot(t_s, euler_deg[:, i], color=_COLOURS[i], label=names[i])
        ax_ang.plot(t_s, euler_ref_deg[:, i], color=_COLOURS[i], ls=":", lw=1.0)
        ax_rate.plot(t_s, np.degrees(rates_rad_s[:, i]), color=_COLOURS[i],
                     label=f"omega_{i + 1}")
        ax_rate.axhline(np.degrees(rho_rad_s[i]), color=_COLOURS[i], ls="--", lw=0.8)
        ax_rate.axhline(-np.degrees(rho_rad_s[i]), color=_COLOURS[i], ls="--", lw=0.8)
        ax_tq.plot(t_s, torque_nm[:, i], color=_COLOURS[i], label=f"Gamma_{i + 1}")
        if applied_nm is not None:
            ax_tq.plot(t_s, applied_nm[:, i], color=_COLOURS[i], ls=":", lw=1.0)
        ax_tq.axhline(gamma_max_nm[i], color=_COLOURS[i], ls="--", lw=0.8)
        ax_tq.axhline(-gamma_max_nm[i], color=_COLOURS[i], ls="--", lw=0.8)
    ax_ang.set_ylabel("Angle (deg)")
    ax_ang.set_title(title or "Attitude (dotted: reference)")
    ax_rate.set_ylabel("Rate (deg/s)")
    ax_rate.set_title("Body rates (dashed: +-rho_i, the slew-rate limits)", fontsize=9)
    ax_tq.set_ylabel("Torque (N m)")
    ax_tq.set_title("Control torque (dashed: bounds Gamma_bar_i; dotted: delivered)", fontsize=9)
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
    )
    fig.savefig(path, dpi=110)
    return fig
