"""Benchmark of the functional core (run by hand: ``.venv/bin/python bench/bench_core.py``).

Prints: the scalar law's cost per call, the batch law's cost per vehicle (N = 100 000),
the batch closed loop (law + RK4 rigid body) in vehicle-steps per second, the in-process
real-time factor of ``sitl simulate`` for both models on the Python loop and on the compiled
kernel (``sitl/kernel_simulate.py``) side by side, and the kernel's first-compile time.
Targets (issue 2): scalar <= 5 us, quadrotor >= 200x real time, batch >= 5 M vehicle-steps/s;
(issue 15): in-process quadrotor >= 2,000x real time.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import timeit

import numpy as np

from airframe.vehicle import load_vehicle
from autopilot import quaternion as quat
from autopilot.law import BoundedLaw, Gains
from sitl.batch import random_attitudes, simulate_rigid_body_batch
from sitl.scenarios import SCENARIOS
from sitl.simulation import Model, simulate


def best_of(fn: object, number: int, repeat: int = 5) -> float:
    """Best time per call (s) over ``repeat`` runs of ``number`` calls."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number  # type: ignore[arg-type]


def main() -> None:
    """Run every benchmark and print one line each."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=100_000, help="vehicles in the batch")
    args = parser.parse_args()
    law = BoundedLaw(Gains.paper())
    q = (0.96, -0.2, 0.1, -0.15)
    w = (0.3, -0.2, 0.1)
    q_d = (0.99, 0.0, 0.0, 0.1411)
    t_id = best_of(lambda: law.torque(q, w), 100_000)
    t_ref = best_of(lambda: law.torque(q, w, q_d), 100_000)
    print(f"scalar law, qd = identity     : {t_id * 1e6:6.2f} us/call")
    print(f"scalar law, qd != identity    : {t_ref * 1e6:6.2f} us/call  (error quaternion (7) "
          "included)")

    n = args.batch
    rng = np.random.default_rng(0)
    qb = random_attitudes(n, rng)
    wb = rng.uniform(-5.0, 5.0, (n, 3))
    t_batch = best_of(lambda: law.torque_batch(qb, wb), 20)
    t_batch_ref = best_of(lambda: law.torque_batch(qb, wb, quat.from_euler_zyx(0.1, 0.2, 0.3)), 20)
    print(f"batch law, N={n}         : {t_batch * 1e9 / n:6.1f} ns/vehicle  "
          f"({n / t_batch / 1e6:.1f} M vehicle-steps/s)")
    print(f"batch law with qd, N={n} : {t_batch_ref * 1e9 / n:6.1f} ns/vehicle  "
          f"({n / t_batch_ref / 1e6:.1f} M vehicle-steps/s)")

    vehicle = load_vehicle()
    t0 = time.perf_counter()
    res = simulate_rigid_body_batch(law, vehicle.inertia_kg_m2, qb, np.zeros((n, 3)),
                                    duration_s=1.0, substeps=vehicle.physics_substeps)
    dt = time.perf_counter() - t0
    print(f"batch closed loop (law + {vehicle.physics_substeps} RK4 substeps), N={n}: "
          f"{n * res.steps / dt / 1e6:.2f} M vehicle-steps/s ({res.steps} steps in {dt:.2f} s)")

    for model in Model:
        rtfs = {path: [] for path in ("0", "1")}
        for _ in range(5):
            for path, runs in rtfs.items():
                os.environ["BA_KERNEL_SIMULATE"] = path
                traj = simulate(SCENARIOS["paper-disturbance"], law, vehicle, model=model)
                runs.append(traj.sim_time_s / traj.wall_time_s)
        os.environ.pop("BA_KERNEL_SIMULATE")
        python, kernel = (statistics.median(rtfs[p]) for p in ("0", "1"))
        print(f"in-process {model.value:10s} paper-disturbance (noise on, "
              f"{vehicle.physics_substeps} substeps), median of 5: Python loop {python:6.0f}x "
              f"({1e6 / (python * vehicle.ahrs.rate_hz):.1f} us/step), compiled kernel "
              f"{kernel:6.0f}x ({1e6 / (kernel * vehicle.ahrs.rate_hz):.2f} us/step), "
              f"{kernel / python:.0f}x faster")
    compile_times()


_FIRST_CALL = """
import time
t0 = time.perf_counter()
from airframe.vehicle import load_vehicle
from autopilot.law import BoundedLaw, Gains
from sitl.scenarios import SCENARIOS
from sitl.simulation import Model, simulate
t1 = time.perf_counter()
for model in Model:
    simulate(SCENARIOS["paper-stabilization"], BoundedLaw(Gains.paper()), load_vehicle(),
             model=model)
print(t1 - t0, time.perf_counter() - t1)
"""


def compile_times() -> None:
    """First compile of the kernel (empty numba cache), then a fresh process on the cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "BA_KERNEL_SIMULATE": "1"}
        for what in ("first compile (empty cache)", "from the disk cache"):
            out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, check=True,
                                 capture_output=True, text=True).stdout.split()
            print(f"kernel {what:28s}: imports {float(out[0]):.2f} s, first simulate() of "
                  f"both models {float(out[1]):.2f} s")
        env["BA_KERNEL_SIMULATE"] = "0"
        out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, check=True,
                             capture_output=True, text=True).stdout.split()
        print(f"Python loop {'(BA_KERNEL_SIMULATE=0)':23s}: imports {float(out[0]):.2f} s, "
              f"first simulate() of both models {float(out[1]):.2f} s")

if __name__ == "__main__":
    main()
