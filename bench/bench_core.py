"""Benchmark of the functional core (run by hand: ``.venv/bin/python bench/bench_core.py``).

Prints: the scalar law's cost per call, the batch law's cost per vehicle (N = 100 000),
the batch closed loop (law + RK4 rigid body) in vehicle-steps per second, and the
in-process real-time factor of ``sitl simulate`` for both models.
Targets (issue 2): scalar <= 5 us, quadrotor >= 200x real time, batch >= 5 M vehicle-steps/s.
"""

from __future__ import annotations

import argparse
import statistics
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
        rtfs = []
        for _ in range(3):
            traj = simulate(SCENARIOS["paper-disturbance"], law, vehicle, model=model)
            rtfs.append(traj.sim_time_s / traj.wall_time_s)
        per_step = 1e6 / (max(rtfs) * vehicle.ahrs.rate_hz)
        print(f"in-process {model.value:10s} (noise on, {vehicle.physics_substeps} substeps): "
              f"{max(rtfs):6.0f}x real time (median {statistics.median(rtfs):.0f}x), "
              f"{per_step:.1f} us per control step")


if __name__ == "__main__":
    main()
