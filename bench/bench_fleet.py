"""Benchmark of one simulator for a fleet: ``.venv/bin/python bench/bench_fleet.py``.

1. In process (``--inproc-periods``): the per-vehicle simulator cost at N vehicles, the whole
   pipeline of :class:`sitl.sim_core.SimCore` (command in, hold, failures, RK4, ground,
   AHRS noise, barometer, the packed sample) for N released vehicles of seeds 0..N-1, and
   of it the plant alone (:meth:`sitl.plant.Plant.advance`, scalar Python RK4), against the
   same N plants stepped as one numpy batch (the RK4 of :mod:`sitl.batch_quadrotor`: lists
   of N-arrays) and one by one by the compiled kernel of the Monte Carlo
   (:func:`sitl.kernels._quad_hold`, numba).  CPU time (``time.process_time``) per vehicle
   and period.
2. Real time (``--count``, ``--seconds``): ``sitl fleet --count N --router`` with one
   simulator (``sitl serve --vehicles N``, the default: each vehicle at its own phase of the
   period), one simulator stepping them all at once (``--in-phase``), and a simulator per
   vehicle (``--sim-per-vehicle``), alternated in the same run (``--repeat`` rounds), every vehicle
   armed over Zenoh; the control periods from each autopilot's flight log (as
   ``bench/bench_zenoh.py``: BA_CONTROLLER_STATUS stamped at each step's start), the worst
   vehicle's p99 of ``|period - 1/76 s|`` against the p99 lateness of a probe thread
   waking at 76 Hz in this process meanwhile (the host's own wake-up latency); CPU of the
   simulator process(es) per vehicle, of each autopilot (mean and max) and the router
   (``/proc/PID/stat``), the simulators' voluntary context switches per second (their
   wake-ups), the load average.  Acceptance (issue 15): worst p99 <= probe p99 + 0.5 ms.
   Beside it, like for like: the probe's own ``|period - 1/76 s|`` p99 (a late wake-up
   counts twice in a period measure, once in a lateness).
   Per control period (1/76 s): the user and system CPU of an autopilot and of the
   simulator per vehicle, and an autopilot's context switches (voluntary: its wake-ups;
   involuntary: preempted), every thread.
3. ``--base TREE``: each mode also run from another checkout of the project (``git worktree
   add /tmp/base HEAD``: the old path), alternated with this one in the same run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from bench_zenoh import LatencyProbe, cpu_seconds, free_tcp_port, machine_cpu_s, pct, zenoh_config
from fleet_tools import arm_fleet, cpu_split, fleet_pids, stop_fleet

from airframe.vehicle import load_vehicle
from mavlink_dialect import mavlink as M
from mavlink_dialect.links import make_codec
from mavlink_dialect.tlog import read_tlog
from sitl.processes import Child

NOMINAL_S = 1.0 / 76.0
MARGIN_MS = 0.5


# ----------------------------------------------------------------------------- in process
def inproc(count: int, periods: int) -> dict[str, float]:
    """Microseconds of CPU per vehicle and period: whole SimCore step, plant, batch, kernel."""
    from sitl.batch_quadrotor import Quadrotor
    from sitl.integrator import renormalise_quaternion, rk4_step
    from sitl.sim_core import ServeConfig, SimCore

    vehicle = load_vehicle()
    cores = [SimCore(vehicle, ServeConfig(lockstep=True, seed=i, system_id=1 + i))
             for i in range(count)]
    u = [0.62, 0.60, 0.62, 0.60] + [0.0] * 12
    armed = M.MAV_MODE_FLAG_SAFETY_ARMED
    lock = M.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP

    def one_period() -> None:
        for c in cores:
            c.actuator(M.MAVLink_hil_actuator_controls_message(c.plant.t_us, u, armed, lock),
                       lockstep=True)
            c.step()
            c.wire()

    for _ in range(5):  # released
        one_period()
    t0 = time.process_time()
    for _ in range(periods):
        one_period()
    whole = (time.process_time() - t0) / (periods * count) * 1e6
    plants = [c.plant for c in cores]
    speeds = [vehicle.geometry.speeds_from_commands(u[:4])] * count
    t0 = time.process_time()
    for _ in range(periods):
        for p, s in zip(plants, speeds, strict=True):
            p.advance(s)
    scalar = (time.process_time() - t0) / (periods * count) * 1e6
    quad = Quadrotor(vehicle)
    y = [np.array([v] * count) for v in plants[0].state]
    cmd = [np.full(count, s) for s in speeds[0]]
    h, substeps = plants[0]._h, len(plants[0]._substeps)  # noqa: SLF001 - same step as Plant
    zero3 = (0.0, 0.0, 0.0)
    t0 = time.process_time()
    for _ in range(periods):
        for _ in range(substeps):
            y = renormalise_quaternion(rk4_step(quad.derivative, y, h, cmd, zero3, zero3),
                                       Quadrotor.Q_START)
    batch = (time.process_time() - t0) / (periods * count) * 1e6
    out = {"count": count, "whole_us": whole, "plant_us": scalar, "batch_numpy_us": batch}
    out["kernel_us"] = _kernel_us(vehicle, plants[0], count, periods)
    return out


def _kernel_us(vehicle: Any, plant: Any, count: int, periods: int) -> float:
    """The compiled single-vehicle RK4 of the Monte Carlo, per vehicle and period (us)."""
    from sitl import kernels

    if not kernels.AVAILABLE:
        return float("nan")
    geo = vehicle.geometry
    b = geo.thrust_coeff_n_s2
    c = (geo.arm_length_m * b, geo.drag_coeff_nm_s2, vehicle.rotor_inertia_kg_m2, b,
         1.0 / vehicle.mass_kg, vehicle.gravity_m_s2, 1.0 / vehicle.motor_time_constant_s)
    jm = np.asarray(vehicle.inertia_kg_m2, dtype=float)
    j, ji = tuple(jm.ravel()), tuple(np.linalg.inv(jm).ravel())
    diagonal = bool(np.count_nonzero(jm - np.diag(np.diag(jm))) == 0)
    ys = [np.array(plant.state, dtype=float) for _ in range(count)]
    cmd = np.array(geo.speeds_from_commands((0.62, 0.60, 0.62, 0.60)))
    work = [np.zeros(17) for _ in range(5)]
    h, substeps = plant._h, len(plant._substeps)  # noqa: SLF001
    kernels._quad_hold(ys[0].copy(), cmd, c, h, substeps, j, ji, diagonal, *work)  # compile
    t0 = time.process_time()
    for _ in range(periods):
        for y in ys:
            kernels._quad_hold(y, cmd, c, h, substeps, j, ji, diagonal, *work)
    return (time.process_time() - t0) / (periods * count) * 1e6


# ----------------------------------------------------------------------------- real time
def ctx_switches(pid: int) -> int:
    """Voluntary context switches of ``pid`` so far (its wake-ups), 0 if it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return 0
    m = re.search(r"^voluntary_ctxt_switches:\s+(\d+)", text, re.M)
    return int(m.group(1)) if m else 0


MODES = {"one simulator": [], "one sim in phase": ["--sim-arg=--in-phase"],
         "sim per vehicle": ["--sim-per-vehicle"]}


async def fleet_run(count: int, seconds: float, mode: str, sim_spin_ms: float | None,
                    tree: str | None = None) -> dict[str, Any]:
    """One real-time fleet, armed, ``seconds`` measured; see the module docstring.

    ``tree``: run that checkout's ``sitl fleet`` (its directory first on ``PYTHONPATH``).
    """
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    work = Path(tempfile.mkdtemp(prefix="bench-fleet-"))
    extra = list(MODES[mode])
    if sim_spin_ms is not None:
        extra.append(f"--sim-arg=--spin-ms={sim_spin_ms:g}")
    env = None
    if tree is not None:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(
            [str(Path(tree).resolve()), *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sitl", "fleet", "--count", str(count), "--router",
        "--zenoh-connect", ep, "--log-dir", str(work / "logs"), *extra,
        stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT, cwd=tree, env=env)
    fleet = Child("fleet", proc)
    sims: list[int] = []
    autopilots: list[int] = []
    router: list[int] = []
    session = None
    try:
        t_start = time.monotonic()
        await fleet.first_line(rf"^fleet: {count} vehicles running", 180)
        startup_s = time.monotonic() - t_start
        pids = fleet_pids(fleet.tail)
        sims, autopilots, router = pids["simulators"], pids["autopilots"], pids["router"]
        fleet.start_draining()
        session = zenoh.open(zenoh_config(ep))
        codec = make_codec(255, 190)
        acks = await arm_fleet(session, codec, count)
        await asyncio.sleep(1.0)  # released and flying
        everyone = sims + autopilots + router
        cpu0 = {p: cpu_seconds(p) for p in everyone}
        split0 = {p: cpu_split(p) for p in sims + autopilots}
        ctx0 = sum(ctx_switches(p) for p in sims)
        load0 = os.getloadavg()[0]
        probe = LatencyProbe()
        probe.start()
        w0 = time.monotonic()
        _, steal0, _ = machine_cpu_s()
        await asyncio.sleep(seconds)
        _, steal1, _ = machine_cpu_s()
        wall = time.monotonic() - w0
        probe.stop.set()
        cpu = {p: (cpu_seconds(p) - cpu0[p]) / wall for p in everyone}
        split1 = {p: cpu_split(p) for p in sims + autopilots}
        split = {p: [(b - a) / (wall / NOMINAL_S) for a, b in zip(before, after, strict=True)]
                 for p in sims + autopilots  # per control period, of those alive throughout
                 if (before := split0[p]) is not None and (after := split1[p]) is not None}
        for p in sorted(set(sims + autopilots) - set(split)):
            print(f"  process {p} ended during the window: its CPU is left out")
        ctx = (sum(ctx_switches(p) for p in sims) - ctx0) / wall
        load1 = os.getloadavg()[0]
    finally:
        await stop_fleet(session, proc)
    vehicles = []
    t_end_us = None
    for path in sorted((work / "logs").glob("*.tlog")):
        stamps = np.array([r.t_us for r in read_tlog(path, types={"BA_CONTROLLER_STATUS"})])
        if len(stamps) < 10:
            continue
        t_end_us = stamps[-1] if t_end_us is None else max(t_end_us, stamps[-1])
        keep = stamps[stamps > stamps[-1] - (seconds + 0.5) * 1e6]  # the window measured
        keep = keep[keep < stamps[-1] - 0.5e6]
        err = np.abs(np.diff(keep) * 1e-6 - NOMINAL_S) * 1e3
        vehicles.append({"sysid": int(re.search(r"sys(\d+)", path.name).group(1)),
                         "periods": len(err), "p99_ms": float(np.percentile(err, 99)),
                         "max_ms": float(err.max())})
    ap = [cpu[p] for p in autopilots]
    per_ap = np.mean([split[p] for p in autopilots if p in split], axis=0)
    per_sim = np.sum([split[p] for p in sims if p in split], axis=0) / count
    return {"count": count, "mode": mode, "tree": tree or "this",
            "autopilot_period": {"user_us": per_ap[0] * 1e6, "sys_us": per_ap[1] * 1e6,
                                 "voluntary": per_ap[2], "involuntary": per_ap[3]},
            "sim_period_per_vehicle": {"user_us": per_sim[0] * 1e6,
                                       "sys_us": per_sim[1] * 1e6},
            "processes": len(sims) + len(autopilots) + len(router), "armed": len(acks),
            "startup_s": startup_s, "vehicles": vehicles,
            "sim_cpu_per_vehicle": sum(cpu[p] for p in sims) / count,
            "autopilot_cpu_mean": float(np.mean(ap)), "autopilot_cpu_max": max(ap),
            "router_cpu": sum(cpu[p] for p in router), "sim_wakeups_hz": ctx,
            "probe_p99_ms": pct(probe.late_ms, 99), "probe_max_ms": max(probe.late_ms),
            # the probe's own |period - 1/76 s| (absolute deadlines: the difference of two
            # latenesses), the vehicles' measure: a late wake-up counts twice in both
            "probe_period_p99_ms": pct(list(np.abs(np.diff(probe.late_ms))), 99),
            "steal_cores": (steal1 - steal0) / wall, "loadavg": (load0, load1)}


def print_run(r: dict[str, Any]) -> bool:
    """One block per run; True when the acceptance holds."""
    v = r["vehicles"]
    if not v:
        print(f"  {r['mode']}: no logs")
        return False
    worst = max(v, key=lambda x: x["p99_ms"])
    ok = len(v) == r["count"] and worst["p99_ms"] <= r["probe_p99_ms"] + MARGIN_MS
    tree = "" if r["tree"] == "this" else f" [{r['tree']}]"
    print(f"  {r['mode']:16s}{tree} ({r['processes']} processes): worst vehicle (sys "
          f"{worst['sysid']}) p99 {worst['p99_ms']:.3f} ms (max {worst['max_ms']:.2f}), probe "
          f"p99 {r['probe_p99_ms']:.3f} ms (max {r['probe_max_ms']:.2f}): "
          f"{'OK' if ok else 'over'} (p99 - probe {worst['p99_ms'] - r['probe_p99_ms']:+.3f} "
          f"ms, limit +{MARGIN_MS}); armed {r['armed']}/{r['count']}, start-up "
          f"{r['startup_s']:.1f} s")
    print(f"  {'':16s} like for like, the probe's |period - 1/76 s| p99 "
          f"{r['probe_period_p99_ms']:.3f} ms: worst vehicle "
          f"{worst['p99_ms'] - r['probe_period_p99_ms']:+.3f} ms over it")
    print(f"  {'':16s} CPU (cores): simulator per vehicle {r['sim_cpu_per_vehicle']:.4f}, "
          f"autopilot each {r['autopilot_cpu_mean']:.4f} (max {r['autopilot_cpu_max']:.4f}), "
          f"router {r['router_cpu']:.3f}, taken by the hypervisor (steal) "
          f"{r['steal_cores']:.3f}; simulator wake-ups {r['sim_wakeups_hz']:.0f}/s; "
          f"load average {r['loadavg'][0]:.1f} -> {r['loadavg'][1]:.1f}")
    a, sv = r["autopilot_period"], r["sim_period_per_vehicle"]
    print(f"  {'':16s} per period: autopilot user {a['user_us']:.0f} + system {a['sys_us']:.0f} "
          f"us, {a['voluntary']:.2f} wake-ups, {a['involuntary']:.2f} preempted; simulator "
          f"per vehicle user {sv['user_us']:.0f} + system {sv['sys_us']:.0f} us")
    return ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--count", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--repeat", type=int, default=1, help="rounds of both modes")
    parser.add_argument("--sim-spin-ms", type=float,
                        help="the simulators' --spin-ms (default: sitl fleet's, 0)")
    parser.add_argument("--inproc-periods", type=int, default=760,
                        help="periods of the in-process part (0: skip it)")
    parser.add_argument("--modes", default=",".join(MODES),
                        help=f"comma-separated, of: {', '.join(MODES)}")
    parser.add_argument("--no-realtime", action="store_true")
    parser.add_argument("--base", metavar="TREE",
                        help="also run each mode from this checkout (the old path), alternated")
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    out: dict[str, Any] = {"ncpu": os.cpu_count(), "loadavg_start": os.getloadavg()}
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    if args.inproc_periods > 0:
        r = inproc(args.count, args.inproc_periods)
        out["inproc"] = r
        print(f"in process, {args.count} vehicles, CPU us per vehicle and period: whole "
              f"SimCore step {r['whole_us']:.1f} (of it the scalar plant RK4 "
              f"{r['plant_us']:.1f}); the plants as one numpy batch "
              f"{r['batch_numpy_us']:.1f}, compiled one by one {r['kernel_us']:.2f}")
    if not args.no_realtime:
        runs = []
        print(f"real time, sitl fleet --count {args.count}, {args.seconds:g} s armed:")
        for _ in range(max(1, args.repeat)):
            for mode in args.modes.split(","):
                for tree in ([args.base] if args.base else []) + [None]:
                    run = asyncio.run(fleet_run(args.count, args.seconds, mode,
                                                args.sim_spin_ms, tree))
                    run["ok"] = print_run(run)
                    runs.append(run)
        out["realtime"] = runs
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
