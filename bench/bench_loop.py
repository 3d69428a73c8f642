"""Benchmark of the two-process MAVLink loop: ``.venv/bin/python bench/bench_loop.py``.

1. Lockstep: ``sitl serve --lockstep`` and ``autopilot --lockstep`` as child processes, a
   ground station arms the vehicle and watches; prints the real-time factor (simulated
   seconds per wall second), the CPU seconds each process used, and the per-step cost
   split measured in process: MAVLink encode/decode of one step's messages, the law and
   mixer, the physics; the rest of the wall time per step is sockets and event loops.
2. Real time (``--realtime S``): a flight of S seconds at 1x; prints the autopilot's
   control-period statistics from its BA_CONTROLLER_STATUS (mean, min, max, RMS error,
   late loops, loops counted and their rate) and the p50/p99 of |period - 1/76 s|
   measured from the status timestamps, and the real-time factor of the simulator.
3. Watchdog (``--watchdog N``): N times, the simulator is stopped (SIGSTOP) under a real-time
   flight; prints the wall time until the autopilot's "AHRS: no sample" STATUSTEXT.
Lockstep runs over TCP and over shared memory (``sitl serve --shm``), alternating in the
same run (``--transports``); the CPU per step of each child comes from /proc (it includes
the spin of the shared-memory reader, :data:`mavlink_dialect.shm_link.SPIN_S`).
Targets (issue 15): TCP >= 80x, shared memory >= 250x with default streams.
Targets (issue 3): lockstep >= 50x real time; real time p99 period error <= 1 ms.  On an
idle machine (these depend on the load, so no test asserts them): mean period within 5 %
of 1/76 s, late loops (period > 1.2/76 s) at most max(3, 5 % of the loops), loop rate
within 5 % of 76 Hz; real-time factor 0.85 to 1.1; watchdog detection within 0.25 s.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import signal
import statistics
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from loop_split import WATCHED, autopilot_step_split, cost_split, payload_split, round_trips_us

import sitl.stack
from gcs.client import GcsClient
from mavlink_dialect import mavlink
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.stack import Stack


async def arm_watching(client: GcsClient, watch: bool) -> None:
    """Wait for the vehicle, ask for what ``gcs fly`` watches (``watch``), arm, let it fly."""
    await client.wait_heartbeat(20)
    if watch:
        for msg_id in WATCHED:
            await client.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1000))
    while await client.arm() != mavlink.MAV_RESULT_ACCEPTED:
        await asyncio.sleep(0.1)
    await asyncio.sleep(0.2)


def profile_children(directory: str) -> None:
    """Run the children of every :class:`Stack` under cProfile, stats into ``directory``.

    ``python -m cProfile -o DIR/NAME-PID.prof -m ...``: the stats are written when the
    child exits on the SIGTERM of :meth:`Stack.stop`; read them with ``pstats``.
    """
    spawn = sitl.stack.spawn
    os.makedirs(directory, exist_ok=True)

    async def profiled(name: str, args: Sequence[str], **kw: Any) -> Any:
        out = os.path.join(directory, f"{name}-{time.monotonic_ns()}.prof")
        return await spawn(name, ["-m", "cProfile", "-o", out, *args], **kw)

    sitl.stack.spawn = profiled  # type: ignore[assignment]


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def sim_time_s(client: GcsClient) -> float:
    """The simulator's time (s), asked of the autopilot with REQUEST_MESSAGE."""
    waiter = asyncio.create_task(client.wait_message("HIL_STATE_QUATERNION", 5))
    await asyncio.sleep(0)
    await client.command_long(mavlink.MAV_CMD_REQUEST_MESSAGE,
                              (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,))
    return (await waiter).time_usec * 1e-6


async def lockstep(seconds: float, watch: bool, transport: str = "tcp") -> dict[str, Any]:
    """Fly armed in lockstep for ``seconds`` of wall time; return the measured figures.

    With ``watch`` the ground station asks for what ``gcs fly`` asks for (:data:`WATCHED`:
    ground truth, attitude, controller status and motors every loop).  Without, the default
    stream rates.
    """
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=True,
                  sim_args=["--init-euler-deg", "-28,13,-23"], transport=transport)
    await stack.start()
    try:
        await arm_watching(client, watch)
        assert stack.sim and stack.autopilot
        pids = {"simulator": stack.sim.process.pid, "autopilot": stack.autopilot.process.pid}
        t0 = await sim_time_s(client)
        cpu0 = {k: cpu_seconds(p) for k, p in pids.items()}
        w0 = time.perf_counter()
        await asyncio.sleep(seconds)
        cpu = {k: cpu_seconds(p) - cpu0[k] for k, p in pids.items()}
        t1 = await sim_time_s(client)
        wall = time.perf_counter() - w0
    finally:
        client.close()
        await stack.stop()
    sim_s = t1 - t0
    spin = {}  # shared memory: wall seconds per period each child spent spinning
    lines = {name: list(child.tail) if child is not None else []
             for name, child in (("simulator", stack.sim), ("autopilot", stack.autopilot))}
    periods = [int(m.group(1)) for line in lines["simulator"]
               for m in [re.search(r"stopped at .* after (\d+) periods", line)] if m]
    for name, tail in lines.items():
        for line in tail:
            match = re.search(r"answers caught by the spin \(([\d.]+) s spinning, ([\d.]+) s "
                              r"of CPU", line)
            if match and periods and periods[0]:
                spin[name] = (float(match.group(1)) / periods[0],
                              float(match.group(2)) / periods[0])
    return {"sim_s": sim_s, "wall_s": wall, "rtf": sim_s / wall, "cpu": cpu,
            "loadavg": os.getloadavg()[0], "spin": spin}


async def realtime(seconds: float) -> dict[str, float]:
    """A real-time flight; control-period figures from the autopilot's own timestamps."""
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=False)
    await stack.start()
    stamps: list[int] = []
    first: list[Any] = []
    last: list[Any] = []
    try:
        await client.wait_heartbeat(20)
        await client.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                  (mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS, 1000))
        while await client.arm() != mavlink.MAV_RESULT_ACCEPTED:
            await asyncio.sleep(0.1)

        def take(m: Any) -> None:
            stamps.append(m.time_usec)
            first[:] = first or [m]
            last[:] = [m]

        client.subscribe("BA_CONTROLLER_STATUS", take)
        sim0, wall0 = await sim_time_s(client), time.perf_counter()
        await asyncio.sleep(seconds)
        sim1, wall1 = await sim_time_s(client), time.perf_counter()
    finally:
        client.close()
        await stack.stop()
    periods = np.diff(np.array(stamps)) * 1e-6
    err = np.abs(periods - 1.0 / 76.0)
    status = last[0]
    span_s = (status.time_usec - first[0].time_usec) * 1e-6
    return {"steps": len(periods), "p50_ms": float(np.percentile(err, 50) * 1e3),
            "p99_ms": float(np.percentile(err, 99) * 1e3), "max_ms": float(err.max() * 1e3),
            "ap_mean_ms": status.period_mean_s * 1e3, "ap_min_ms": status.period_min_s * 1e3,
            "ap_max_ms": status.period_max_s * 1e3, "ap_rms_ms": status.period_rms_s * 1e3,
            "ap_late": status.late_count, "ap_loops": status.loop_count,
            "ap_watchdog_trips": status.watchdog_trips,
            "ap_rate_hz": (status.loop_count - first[0].loop_count) / span_s,
            "rtf": (sim1 - sim0) / (wall1 - wall0)}


async def watchdog(repeats: int) -> list[float]:
    """Wall seconds from stopping the simulator (SIGSTOP) to "AHRS: no sample", each time."""
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=False)
    await stack.start()
    assembler = StatusTextAssembler()
    texts: asyncio.Queue[tuple[float, str]] = asyncio.Queue()

    def take(m: Any) -> None:
        got = assembler.add(m)
        if got is not None:
            texts.put_nowait((time.monotonic(), got[1]))

    detections: list[float] = []
    try:
        await client.wait_heartbeat(20)
        while await client.arm() != mavlink.MAV_RESULT_ACCEPTED:
            await asyncio.sleep(0.1)
        client.subscribe("STATUSTEXT", take)
        assert stack.sim is not None
        for _ in range(repeats):
            await asyncio.sleep(1.0)  # flying again, samples resumed
            while not texts.empty():
                texts.get_nowait()
            os.kill(stack.sim.process.pid, signal.SIGSTOP)
            t0 = time.monotonic()
            try:
                while True:
                    t, text = await asyncio.wait_for(texts.get(), 10.0)
                    if "AHRS: no sample" in text:
                        detections.append(t - t0)
                        break
            finally:
                os.kill(stack.sim.process.pid, signal.SIGCONT)
    finally:
        client.close()
        await stack.stop()
    return detections


def main() -> None:
    """Run the benchmarks and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=5.0, help="lockstep wall seconds")
    parser.add_argument("--realtime", type=float, default=0.0, metavar="S",
                        help="also fly S seconds in real time (60 for the issue's figure)")
    parser.add_argument("--watchdog", type=int, default=0, metavar="N",
                        help="also time the watchdog's detection of a stopped simulator N times")
    parser.add_argument("--runs", type=int, default=1, metavar="N",
                        help="lockstep runs of each configuration, alternating (median shown)")
    parser.add_argument("--profile", metavar="DIR",
                        help="run the children under cProfile, their stats into DIR")
    parser.add_argument("--only", choices=["default", "watch"],
                        help="one lockstep configuration only")
    parser.add_argument("--transports", default="tcp,shm", metavar="LIST",
                        help="lockstep transports, side by side (default tcp,shm)")
    parser.add_argument("--split-only", action="store_true",
                        help="only the in-process cost split (no processes)")
    args = parser.parse_args()
    if args.split_only:
        for name, us in (*cost_split().items(), *autopilot_step_split(watch=False).items(),
                         *autopilot_step_split().items(), *payload_split().items()):
            print(f"  {name:55s}: {us:6.1f}")
        return
    if args.profile:
        profile_children(args.profile)
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
          f"{os.getloadavg()[2]:.2f}; {os.cpu_count()} CPUs")
    transports = [t for t in args.transports.split(",") if t]
    unknown = set(transports) - set(sitl.stack.TRANSPORTS)
    if unknown:
        parser.error(f"--transports: unknown {sorted(unknown)}; known {sitl.stack.TRANSPORTS}")
    configs = [(w, t) for w in (False, True) for t in transports
               if args.only is None or args.only == ("watch" if w else "default")]
    results: dict[tuple[bool, str], list[dict[str, Any]]] = {c: [] for c in configs}
    for _ in range(max(1, args.runs)):
        for watch, transport in configs:
            results[watch, transport].append(asyncio.run(lockstep(args.seconds, watch,
                                                                  transport)))
    for watch, transport in configs:
        runs = results[watch, transport]
        who = ("a ground station taking truth, attitude, status and motors every loop"
               if watch else "default stream rates")
        r = sorted(runs, key=lambda x: x["rtf"])[len(runs) // 2]
        rtfs = ", ".join(f"{x['rtf']:.1f}x" for x in runs)
        print(f"lockstep over {transport}, {who}: median "
              f"{statistics.median(x['rtf'] for x in runs):.1f}x real "
              f"time (runs: {rtfs}; median run {r['sim_s']:.1f} s simulated in "
              f"{r['wall_s']:.1f} s); CPU s: " + ", ".join(f"{k} {v:.2f}"
                                                         for k, v in r["cpu"].items()))
        steps = r["sim_s"] * 76.0
        print(f"  wall per step {r['wall_s'] / steps * 1e6:.0f} us; CPU per step " + ", ".join(
            f"{k} {v / steps * 1e6:.0f} us" for k, v in r["cpu"].items())
            + f"; load average at the end {r['loadavg']:.2f}")
        if r["spin"]:  # over the whole run (start and the GCS's requests included)
            print("  spinning for the answer per period (whole run): " + ", ".join(
                f"{k} {w * 1e6:.0f} us wall, {c * 1e6:.0f} us CPU"
                for k, (w, c) in r["spin"].items()))
            work = {k: v / steps - r["spin"][k][1] for k, v in r["cpu"].items()}
            print("  CPU per step without the spin: " + ", ".join(
                f"{k} {v * 1e6:.0f} us" for k, v in work.items())
                + f"; their sum {sum(work.values()) * 1e6:.0f} us = "
                f"{1 / 76 / sum(work.values()):.0f}x real time if run back to back")
    for name, us in cost_split().items():
        print(f"  {name:36s}: {us:6.1f} us/step")
    for name, us in round_trips_us().items():  # the transports' own floor
        print(f"  {name:55s}: {us:6.1f} us")
    for name, us in (*autopilot_step_split(watch=False).items(),
                     *autopilot_step_split().items(), *payload_split().items()):
        print(f"  in process, {name:55s}: {us:6.1f}")
    if args.realtime > 0:
        r = asyncio.run(realtime(args.realtime))
        print(f"real time 1x, {args.realtime:g} s, {r['steps']} periods: |period - 1/76 s| "
              f"p50 {r['p50_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms, max {r['max_ms']:.3f} ms; "
              f"autopilot perf: mean {r['ap_mean_ms']:.3f} ms, min {r['ap_min_ms']:.3f} ms, "
              f"max {r['ap_max_ms']:.3f} ms, rms err {r['ap_rms_ms']:.3f} ms, late "
              f"{r['ap_late']} of {r['ap_loops']} loops "
              f"({100.0 * r['ap_late'] / max(1, r['ap_loops']):.1f} %), watchdog trips "
              f"{r['ap_watchdog_trips']}, loop rate "
              f"{r['ap_rate_hz']:.2f} Hz (nominal 76); real-time factor {r['rtf']:.3f}")
    if args.watchdog > 0:
        d = asyncio.run(watchdog(args.watchdog))
        print(f"watchdog, {len(d)} stops of the simulator: \"AHRS: no sample\" after "
              f"min {min(d):.3f} s, median {float(np.median(d)):.3f} s, max {max(d):.3f} s")


if __name__ == "__main__":
    main()
