"""``python -m sitl montecarlo``: Theorem 1 and Remark 4 checked over many initial states.

Options: ``--model``, ``--law bounded|no-sign-selection|unbounded`` (26), (11), (31),
``--cases``, ``--duration``, ``--seed``, ``--rates-deg-s`` (the rate box, default rho),
the gains and vehicle as ``sitl simulate``, ``--workers``, ``--scheduler`` (Dask),
``--backend``, ``--grid-roll-pitch-deg`` (region of attraction), ``--design-chart``,
``--json``, ``--out`` (plots, per-case results ``cases.npy``, worst-case scenario files).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from airframe.vehicle import load_vehicle
from autopilot.gain_params import add_gain_options, paper_gains_with
from mavlink_dialect.cliargs import (
    floats_arg,
    int_arg,
    positive_float_arg,
    seed_arg,
)
from sitl.montecarlo_options import BACKENDS, CHUNK_CASES, LAWS, MAX_HEIGHT_LOSS_M, MODELS

if TYPE_CHECKING:  # numpy and the batch modules are imported by the run only (issue 15)
    import numpy as np

    from sitl.montecarlo import ChunkResult, MonteCarloConfig



def case_columns() -> tuple[str, ...]:
    """Columns of ``OUT/cases.npy`` (one row per case, in case order)."""
    from sitl.batch import COLUMNS

    return ("q0", "q1", "q2", "q3", "p_rad_s", "q_rad_s", "r_rad_s", *COLUMNS)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def add_parser(sub: Any) -> None:
    """Register ``montecarlo`` on the ``sitl`` subcommands."""
    p = sub.add_parser("montecarlo", help="Monte Carlo of the closed loop over SO(3): "
                       "convergence, settle times, bounds, unwinding, region of attraction")
    p.add_argument("--model", choices=MODELS, default="rigid-body",
                   help="rigid body (5)-(6) (default) or quadrotor (32)-(42)")
    p.add_argument("--law", choices=list(LAWS), default="bounded",
                   help="bounded (26) (default), no-sign-selection (11), unbounded (31)")
    p.add_argument("--cases", type=int_arg("an integer", "cases must be 1..1e9", 1, 10**9),
                   default=1000,
                   help="cases (default 1000; per grid cell with --grid-roll-pitch-deg)")
    p.add_argument("--duration", type=positive_float_arg, default=10.0, metavar="S",
                   help="simulated seconds per case (default 10)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of every chunk's stream")
    p.add_argument("--rates-deg-s", type=floats_arg(3, "deg/s"), metavar="X,Y,Z",
                   help="initial rates uniform in [-X, X] x ... (deg/s, default rho)")
    add_gain_options(p)
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the paper's)")
    p.add_argument("--workers", type=int_arg("an integer", "workers must be 1..1024", 1, 1024),
                   default=None, help=f"worker processes (default all cores: {_cores()})")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the chunks on a Dask distributed scheduler (tcp://HOST:PORT)")
    p.add_argument("--backend", choices=BACKENDS, default=BACKENDS[0],
                   help="compiled kernels (numba, default) or the numpy reference")
    p.add_argument("--chunk-cases", type=int_arg("an integer", "chunk size must be 1..1e6", 1,
                                                 10**6),
                   default=CHUNK_CASES, help=f"cases per chunk and random stream (default "
                   f"{CHUNK_CASES}; the cases drawn depend on it, not on --workers)")
    p.add_argument("--grid-roll-pitch-deg", type=positive_float_arg, metavar="STEP",
                   help="region of attraction: roll and pitch on a grid STEP deg apart, "
                   "--cases samples of yaw and rates per cell")
    p.add_argument("--max-height-loss-m", type=positive_float_arg, default=MAX_HEIGHT_LOSS_M,
                   metavar="M", help="height a region-of-attraction sample may lose "
                   f"(default {MAX_HEIGHT_LOSS_M:g} m)")
    p.add_argument("--design-chart", action="store_true",
                   help="gain design chart: settle times over kappa in (0, kappa_max] and "
                   "rho scales (plot in --out)")
    p.add_argument("--worst", type=int_arg("an integer", "worst must be 0..100", 0, 100),
                   default=5, help="worst cases reported and written (default 5)")
    p.add_argument("--json", metavar="PATH", default="-",
                   help="where to write the JSON summary ('-' stdout, the default)")
    p.add_argument("--out", metavar="DIR",
                   help="write plots, cases.npy and the worst cases as scenario files here")
    p.set_defaults(func=run_montecarlo)


def config_from_args(args: argparse.Namespace) -> MonteCarloConfig:
    """The run the options describe (GainError, VehicleError or MonteCarloError)."""
    from sitl.montecarlo import MonteCarloConfig, MonteCarloError

    gains = paper_gains_with(args.kappa, args.rho, args.gamma_max)
    box = gains.rho_rad_s if args.rates_deg_s is None else tuple(
        math.radians(r) for r in args.rates_deg_s)
    if args.rates_deg_s is not None and min(args.rates_deg_s) < 0.0:
        raise MonteCarloError(f"--rates-deg-s must be >= 0, got {args.rates_deg_s}")
    if args.grid_roll_pitch_deg is not None and args.grid_roll_pitch_deg > 90.0:
        raise MonteCarloError("--grid-roll-pitch-deg must be at most 90 deg")
    if args.duration > 3600.0:
        raise MonteCarloError(f"--duration at most 3600 s, got {args.duration:g}")
    return MonteCarloConfig(
        model=args.model, law=args.law, cases=args.cases, duration_s=args.duration,
        seed=args.seed, rates_box_rad_s=box, gains=gains, vehicle=load_vehicle(args.vehicle),
        backend=args.backend, chunk_cases=args.chunk_cases,
        grid_step_deg=args.grid_roll_pitch_deg)


class _Progress:
    """One progress line on stderr (when it is a terminal): chunks, cases, rate, time."""

    def __init__(self, total_chunks: int, total_cases: int) -> None:
        self.total_chunks, self.total_cases = total_chunks, total_cases
        self.live = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.chunks = self.cases = 0

    def update(self, cases: int) -> None:
        self.chunks += 1
        self.cases += cases
        if not self.live:
            return
        dt = time.perf_counter() - self.t0
        bar = int(30 * self.chunks / self.total_chunks)
        sys.stderr.write(f"\rmontecarlo [{'#' * bar}{'.' * (30 - bar)}] {self.cases}/"
                         f"{self.total_cases} cases, {dt:.1f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.live:
            sys.stderr.write("\n")


def run(config: MonteCarloConfig, *, workers: int = 1, scheduler: str | None = None,
        worst: int = 5, max_height_loss_m: float = MAX_HEIGHT_LOSS_M,
        out_dir: Path | None = None, progress: bool = False) -> dict[str, Any]:
    """Run ``config``; the JSON summary (and ``out_dir/cases.npy`` when given)."""
    import numpy as np

    from sitl.montecarlo import chunk_results
    from sitl.montecarlo_report import Aggregate

    columns = case_columns()
    agg = Aggregate(config, worst=worst, max_height_loss_m=max_height_loss_m)
    cases = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        cases = np.lib.format.open_memmap(out_dir / "cases.npy", mode="w+", dtype=np.float64,
                                          shape=(config.total_cases, len(columns)))
    bar = _Progress(config.chunks, config.total_cases) if progress else None
    t0 = time.perf_counter()
    try:
        for res in chunk_results(config, workers, scheduler):
            agg.add(res)
            if cases is not None:
                _store(cases, res)
            if bar is not None:
                bar.update(res.metrics.shape[0])
    finally:
        if bar is not None:
            bar.close()
    report = agg.report(time.perf_counter() - t0)
    if cases is not None:
        cases.flush()
        del cases
        report["cases_file"] = str(out_dir / "cases.npy")
        report["cases_columns"] = list(columns)
    return report


def _store(cases: np.ndarray, res: ChunkResult) -> None:
    n = res.metrics.shape[0]
    rows = cases[res.start:res.start + n]
    rows[:, 0:4] = res.q0
    rows[:, 4:7] = res.omega0_rad_s
    rows[:, 7:] = res.metrics


def write_worst_cases(report: dict[str, Any], config: MonteCarloConfig, out_dir: Path) -> None:
    """Each worst case as a scenario file ``sitl simulate`` replays; paths in the report."""
    from sitl.scenario_files import scenario_toml

    folder = out_dir / "worst"
    folder.mkdir(parents=True, exist_ok=True)
    # High enough that even a free fall over the whole run stays clear of the ground (the
    # batch has no ground; once level at T = m g the vehicle keeps its sink rate).
    g = config.vehicle.gravity_m_s2
    height = 10.0 + (0.5 * g * config.duration_s**2 if config.quadrotor else 0.0)
    for rank, case in enumerate(report["worst_cases"], start=1):
        name = f"mc-{config.model}-{config.law}-seed{config.seed}-case{case['case']}"
        init = case["initial"]
        text = scenario_toml(
            name=name, description=f"Monte Carlo worst case {rank}: settle "
            f"{case['settle_time_s']} s, converged {case['converged']}",
            model=config.model, law=config.law, duration_s=config.duration_s,
            seed=config.seed, gains=config.gains, euler_deg=init["euler_deg"],
            rates_deg_s=init["rates_deg_s"],
            height_m=height)
        path = folder / f"worst-{rank}.toml"
        path.write_text(text, encoding="utf-8")
        case["scenario_file"] = str(path)


def run_montecarlo(args: argparse.Namespace) -> int:
    """``sitl montecarlo``: run, then write the JSON, the plots and the worst cases."""
    config = config_from_args(args)
    out_dir = Path(args.out) if args.out else None
    workers = args.workers if args.workers is not None else _cores()
    if args.design_chart:
        from sitl.montecarlo_design import design_chart

        report = design_chart(config, workers=workers, scheduler=args.scheduler,
                              out_dir=out_dir)
    else:
        report = run(config, workers=workers, scheduler=args.scheduler, worst=args.worst,
                     max_height_loss_m=args.max_height_loss_m, out_dir=out_dir,
                     progress=True)
        if out_dir is not None:
            write_worst_cases(report, config, out_dir)
            from sitl.montecarlo_plots import plot_report

            report["plots"] = plot_report(report, out_dir)
    text = json.dumps(report, indent=2)
    if args.json == "-":
        print(text)
    else:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n", encoding="utf-8")
    return 0
