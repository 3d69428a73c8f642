"""The gain design chart: settle-time distribution over kappa and a scale of rho.

Theorem 1 allows ``0 < kappa <= kappa_max = min(gamma_max) / 2``; Corollary 1 makes rho
the slew-rate limits.  For kappa at ``kappa_max * (0.1, 0.2, ..., 1.0)`` and rho scaled by
``(0.5, 1, 2)`` the chart runs the Monte Carlo (same seed, same rate box in deg/s for
every point) and plots the settle-time p50 with its p5..p95 band: a user reads off the
gains that settle fast enough for the slew limits they need.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from autopilot.law import Gains
from sitl.montecarlo import MonteCarloConfig
from sitl.montecarlo_report import EQUATIONS

KAPPA_FRACTIONS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
RHO_SCALES = (0.5, 1.0, 2.0)


def design_chart(config: MonteCarloConfig, *, workers: int = 1, scheduler: str | None = None,
                 out_dir: Path | None = None) -> dict[str, Any]:
    """Run every (kappa, rho scale) point; the chart's data (and ``design_chart.png``)."""
    from sitl.montecarlo_cli import run

    gmax = config.gains.gamma_max_nm
    kappa_max = min(gmax) / 2.0
    rows = []
    for scale in RHO_SCALES:
        row: dict[str, Any] = {"rho_scale": scale, "kappa": [], "p5": [], "p50": [],
                               "p95": [], "converged_fraction": []}
        for frac in KAPPA_FRACTIONS:
            gains = Gains(kappa=frac * kappa_max,
                          rho_rad_s=tuple(scale * r for r in config.gains.rho_rad_s),
                          gamma_max_nm=gmax)
            point = dataclasses.replace(config, gains=gains, grid_step_deg=None)
            report = run(point, workers=workers, scheduler=scheduler, worst=0)
            row["kappa"].append(gains.kappa)
            for key in ("p5", "p50", "p95"):
                row[key].append(report["settle_time_s"][key])
            row["converged_fraction"].append(report["converged_fraction"])
        rows.append(row)
    chart = {"model": config.model, "law": config.law, "equation": EQUATIONS[config.law],
             "cases": config.cases, "duration_s": config.duration_s, "seed": config.seed,
             "kappa_max": kappa_max, "gamma_max_nm": list(gmax),
             "rho_rad_s": list(config.gains.rho_rad_s), "rows": rows}
    if out_dir is not None:
        from sitl.montecarlo_plots import plot_design_chart

        out_dir.mkdir(parents=True, exist_ok=True)
        chart["plot"] = str(plot_design_chart(chart, out_dir / "design_chart.png"))
    return chart

