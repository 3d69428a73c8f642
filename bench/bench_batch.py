"""Benchmark of the Monte Carlo batch loops (issue 14), numba and numpy side by side.

Run by hand: ``.venv/bin/python bench/bench_batch.py`` (about 5 minutes on 2 cores;
``--quick`` for a one-minute check).  Prints:

1. the first JIT compile of both kernels (in a fresh process with an empty cache);
2. vehicle-steps/s of the closed loop (law + allocation + RK4 + per-case figures) for the
   rigid body and the quadrotor, one process, numba vs numpy, N cases of 1 s;
3. the same through the runner on every core (``--workers``), cases of 10 s (worker
   start-up included);
4. 10^6 rigid-body cases of 10 s: wall time, numba vs numpy (numpy on fewer cases,
   extrapolated at its measured rate, unless ``--full-numpy``);
5. 10^7 cases in chunks: peak memory (``resource.getrusage`` max RSS of this process and
   of the largest worker).

Targets: compiled rigid body >= 20 M vehicle-steps/s, quadrotor >= 5 M/s, 10^6 x 10 s in
under 60 s, 10^7 cases under 2 GB.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from airframe.vehicle import load_vehicle
from autopilot.law import Gains
from sitl.batch import LoopSpec, uniform_quaternions
from sitl.kernels import run_metrics
from sitl.montecarlo import CHUNK_CASES, MonteCarloConfig
from sitl.montecarlo_cli import run

VEHICLE = load_vehicle()
PAPER = Gains.paper()

COMPILE = """
import time, numpy as np
t0 = time.perf_counter()
from airframe.vehicle import load_vehicle
from autopilot.law import Gains
from sitl.batch import LoopSpec
from sitl.kernels import run_metrics
spec = LoopSpec.of("bounded", Gains.paper(), load_vehicle(), 0.05)
q = np.array([[1.0, 0.0, 0.0, 0.0]]); w = np.zeros((1, 3))
t1 = time.perf_counter()
run_metrics(spec, False, q, w)
t2 = time.perf_counter()
run_metrics(spec, True, q, w)
t3 = time.perf_counter()
print(f"{t2 - t1:.2f} {t3 - t2:.2f}")
"""


def first_compile() -> tuple[float, float]:
    """Seconds to compile the rigid-body and quadrotor kernels with an empty cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", COMPILE], env=env, capture_output=True,
                             text=True, check=True).stdout.split()
    return float(out[0]), float(out[1])


def loop_rate(quadrotor: bool, backend: str, n: int) -> float:
    """Vehicle-steps/s of one process over ``n`` cases of 1 s (kernels warmed up)."""
    spec = LoopSpec.of("bounded", PAPER, VEHICLE, 1.0)
    rng = np.random.default_rng(0)
    q = uniform_quaternions(n, rng)
    w = rng.uniform(-1.0, 1.0, (n, 3)) * np.array(PAPER.rho_rad_s)
    run_metrics(spec, quadrotor, q[:8], w[:8], backend)
    t0 = time.perf_counter()
    run_metrics(spec, quadrotor, q, w, backend)
    return n * spec.steps / (time.perf_counter() - t0)


def runner(model: str, backend: str, cases: int, duration_s: float,
           workers: int) -> dict:
    """A Monte Carlo run through the runner (chunks over worker processes).

    numpy runs chunks of 65536 cases (its cost per step is mostly per call, so the default
    4096 would slow it down); numba the default chunks.
    """
    chunk = 65536 if backend == "numpy" else CHUNK_CASES
    config = MonteCarloConfig(model=model, law="bounded", cases=cases, duration_s=duration_s,
                              seed=0, rates_box_rad_s=PAPER.rho_rad_s, gains=PAPER,
                              vehicle=VEHICLE, backend=backend, chunk_cases=chunk)
    return run(config, workers=workers)


def main() -> None:
    """Run every benchmark and print one line each."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="small sizes (a minute)")
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--full-numpy", action="store_true",
                        help="run numpy on all 10^6 cases too (about 4 minutes on 2 cores)")
    args = parser.parse_args()
    workers = args.workers
    n_loop = 20_000 if args.quick else 100_000
    million = 50_000 if args.quick else 1_000_000
    ten_million = 500_000 if args.quick else 10_000_000

    rigid_c, quad_c = first_compile()
    print(f"first JIT compile (empty cache): rigid body {rigid_c:.1f} s, quadrotor "
          f"{quad_c:.1f} s (cached on disk afterwards)")

    print(f"{'closed loop, 1 process, N=' + str(n_loop):44s} {'numba':>12s} {'numpy':>12s}")
    for model, quad in (("rigid body", False), ("quadrotor", True)):
        fast = loop_rate(quad, "numba", n_loop)
        ref = loop_rate(quad, "numpy", n_loop)
        print(f"  {model:42s} {fast / 1e6:9.2f} M/s {ref / 1e6:9.2f} M/s  "
              f"(x{fast / ref:.1f})")

    print(f"{'runner, ' + str(workers) + ' workers, 10 s cases':44s} {'numba':>12s} "
          f"{'numpy':>12s}")
    for model, cases in (("rigid-body", 2 * n_loop), ("quadrotor", n_loop)):
        fast = runner(model, "numba", cases, 10.0, workers)["vehicle_steps_per_s"]
        ref = runner(model, "numpy", cases // 4, 10.0, workers)["vehicle_steps_per_s"]
        print(f"  {model + f' ({cases} cases)':42s} {fast / 1e6:9.2f} M/s {ref / 1e6:9.2f} M/s"
              f"  (x{fast / ref:.1f})")

    fast = runner("rigid-body", "numba", million, 10.0, workers)
    if args.full_numpy:
        ref = runner("rigid-body", "numpy", million, 10.0, workers)
        ref_wall, note = ref["wall_time_s"], "measured"
    else:
        ref = runner("rigid-body", "numpy", million // 20, 10.0, workers)
        ref_wall, note = ref["wall_time_s"] * 20, f"extrapolated from {million // 20} cases"
    print(f"{million} rigid-body cases x 10 s: numba {fast['wall_time_s']:.1f} s wall "
          f"({fast['vehicle_steps_per_s'] / 1e6:.1f} M/s, converged_fraction "
          f"{fast['converged_fraction']}, violations {fast['torque_bound_violations']}, "
          f"unwinding {fast['unwinding_fraction']}); numpy {ref_wall:.1f} s ({note})")

    t0 = time.perf_counter()
    big = runner("rigid-body", "numba", ten_million, 1.0, workers)
    wall = time.perf_counter() - t0
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"{ten_million} rigid-body cases x 1 s in chunks of 4096: {wall:.1f} s wall, "
          f"peak RSS {me:.0f} MiB (this process) and {kids:.0f} MiB (largest worker); "
          f"{big['vehicle_steps_per_s'] / 1e6:.1f} M/s")


if __name__ == "__main__":
    main()
