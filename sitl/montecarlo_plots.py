"""Figures of a Monte Carlo run: settle times, the region-of-attraction map, the gain chart.

Each function takes the JSON report (or the chart's data) and writes PNG files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_report(report: dict[str, Any], out_dir: Path) -> dict[str, str]:
    """The run's figures in ``out_dir``: ``settle.png`` and, with a grid, ``roa.png``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"settle": str(plot_settle(report, out_dir / "settle.png"))}
    if "grid" in report:
        paths["roa"] = str(plot_roa(report, out_dir / "roa.png"))
    return paths


def plot_settle(report: dict[str, Any], path: Path) -> Path:
    """Histogram of the settle times from ``cases.npy`` when there is one, else a summary."""
    fig, ax = plt.subplots(figsize=(7, 4))
    cases_file = report.get("cases_file")
    if cases_file:
        data = np.load(cases_file, mmap_mode="r")
        col = report["cases_columns"].index("settle_time_s")
        settle = np.asarray(data[:, col])
        finite = settle[np.isfinite(settle)]
        ax.hist(finite, bins=60, color="tab:blue")
        never = settle.size - finite.size
        ax.set_title(f"{report['model']}, law {report['equation']}: {report['cases']} cases, "
                     f"{never} never settled")
    st = report["settle_time_s"]
    for key, colour in (("p50", "tab:green"), ("p95", "tab:orange"), ("max", "tab:red")):
        if st[key] is not None:
            ax.axvline(st[key], color=colour, label=f"{key} {st[key]:.2f} s")
    ax.set_xlabel("settle time (s): geodesic error within 5 deg to the end")
    ax.set_ylabel("cases")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_roa(report: dict[str, Any], path: Path) -> Path:
    """Map of the fraction of samples that converge within the height allowed (roll, pitch)."""
    grid = report["grid"]
    roll, pitch = np.array(grid["roll_deg"]), np.array(grid["pitch_deg"])
    ok = np.array(grid["ok_fraction"])
    fig, ax = plt.subplots(figsize=(9, 5))
    step = grid["step_deg"]
    mesh = ax.pcolormesh(np.append(roll - step / 2, roll[-1] + step / 2),
                         np.append(pitch - step / 2, pitch[-1] + step / 2), ok,
                         vmin=0.0, vmax=1.0, cmap="viridis", shading="flat")
    fig.colorbar(mesh, ax=ax, label="fraction converged, height lost <= "
                 f"{grid['max_height_loss_allowed_m']:g} m")
    tilt = report.get("roa_max_tilt_deg")
    if tilt is not None:
        # the curve acos(cos r cos p) = tilt
        c = np.cos(np.radians(tilt))
        r = np.linspace(-tilt, tilt, 361)
        cp = np.clip(c / np.cos(np.radians(r)), -1.0, 1.0)
        p = np.degrees(np.arccos(cp))
        ax.plot(np.concatenate([r, r[::-1]]), np.concatenate([p, -p[::-1]]), "w--",
                label=f"roa_max_tilt_deg {tilt:.1f}")
    ax.plot([-40, 40, 40, -40, -40], [-40, -40, 40, 40, -40], "r:", label="Remark 4: 40 deg")
    ax.set_xlabel("initial roll (deg)")
    ax.set_ylabel("initial pitch (deg)")
    ax.set_title(f"{report['model']}, law {report['equation']}: {grid['cases_per_cell']} "
                 "samples of yaw and rates per cell")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_design_chart(chart: dict[str, Any], path: Path) -> Path:
    """Settle-time p50 (line) and p5..p95 (band) over kappa, one curve per rho scale."""
    fig, ax = plt.subplots(figsize=(8, 5))
    for row in chart["rows"]:
        k = np.array(row["kappa"])
        p50 = np.array([np.nan if v is None else v for v in row["p50"]], dtype=float)
        p5 = np.array([np.nan if v is None else v for v in row["p5"]], dtype=float)
        p95 = np.array([np.nan if v is None else v for v in row["p95"]], dtype=float)
        line, = ax.plot(k, p50, "o-", label=f"rho x {row['rho_scale']:g}")
        ax.fill_between(k, p5, p95, color=line.get_color(), alpha=0.15)
    ax.axvline(chart["kappa_max"], color="k", ls=":", label="kappa_max = min(gamma_max)/2")
    ax.set_xlabel("kappa (N m)")
    ax.set_ylabel("settle time (s), p50 and p5..p95")
    ax.set_title(f"{chart['model']}, law {chart['equation']}: {chart['cases']} cases per point")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
