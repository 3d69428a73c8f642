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
Targets (issue 3): lockstep >= 50x real time; real time p99 period error <= 1 ms.  On an
idle machine (these depend on the load, so no test asserts them): mean period within 5 %
of 1/76 s, late loops (period > 1.2/76 s) at most max(3, 5 % of the loops), loop rate
within 5 % of 76 Hz; real-time factor 0.85 to 1.1; watchdog detection within 0.25 s.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import time
import timeit
from typing import Any

import numpy as np

from airframe.vehicle import load_vehicle
from autopilot.controller import AttitudeController
from autopilot.law import BoundedLaw, Gains
from gcs.client import GcsClient
from mavlink_dialect import mavlink
from mavlink_dialect.links import make_codec
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.plant import Plant
from sitl.stack import Stack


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


async def lockstep(seconds: float, watch: bool) -> dict[str, Any]:
    """Fly armed in lockstep for ``seconds`` of wall time; return the measured figures.

    With ``watch`` the ground station asks for what ``gcs fly`` asks for: ground truth,
    attitude and controller status every loop.  Without, the default stream rates.
    """
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=True,
                  sim_args=["--init-euler-deg", "-28,13,-23"])
    await stack.start()
    try:
        await client.wait_heartbeat(20)
        if watch:
            for msg_id in (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                           mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                           mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS):
                await client.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1000))
        while await client.arm() != mavlink.MAV_RESULT_ACCEPTED:
            await asyncio.sleep(0.1)
        await asyncio.sleep(0.2)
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
    return {"sim_s": sim_s, "wall_s": wall, "rtf": sim_s / wall, "cpu": cpu}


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


def cost_split() -> dict[str, float]:
    """In-process cost (us) of the pieces of one lockstep step."""
    vehicle = load_vehicle()
    law = BoundedLaw(Gains.paper())
    ctrl = AttitudeController(law, vehicle.geometry)
    plant = Plant(vehicle, init_euler_deg=(-28, 13, -23))
    sim, ap, gcs = make_codec(1, 25), make_codec(1, 1), make_codec(255, 190)
    s = plant.sample()
    hil = mavlink.MAVLink_hil_state_quaternion_message(1, [1, 0, 0, 0], 0, 0, 0, 0, 0, 488000,
                                                       0, 0, 0, 0, 0, 0, 0, 0)
    att = mavlink.MAVLink_attitude_quaternion_message(1, *s.q, *s.omega_rad_s, [0, 0, 0, 0])
    act = mavlink.MAVLink_hil_actuator_controls_message(1, [0.5] * 16, 129, 1)
    status = mavlink.MAVLink_ba_controller_status_message(1, [0, 0, 0], [0, 0, 0], 0, 0, 0.075,
                                                          0.1, 0.013, 0.013, 0.013, 0, 0, 1)
    sample_frames = hil.pack(sim) + att.pack(sim)
    act_frame = act.pack(ap)
    tele_frame = hil.pack(ap) + att.pack(ap) + status.pack(ap)
    n = 5000

    def per(fn: Any) -> float:
        return min(timeit.repeat(fn, number=n, repeat=3)) / n * 1e6

    cmd = vehicle.geometry.speeds_from_commands((0.77, 0.77, 0.77, 0.77))
    return {
        "encode (sim 2 + autopilot 4 msgs)": per(lambda: (hil.pack(sim), att.pack(sim),
                                                           act.pack(ap), hil.pack(ap),
                                                           att.pack(ap), status.pack(ap))),
        "decode (autopilot 2, sim 1)": per(lambda: (ap.parse_buffer(sample_frames),
                                                     sim.parse_buffer(act_frame))),
        "decode (ground station 3)": per(lambda: gcs.parse_buffer(tele_frame)),
        "law + mixer": per(lambda: ctrl.step(s.q, s.omega_rad_s, (1, 0, 0, 0), 4.59)),
        f"physics ({vehicle.physics_substeps} RK4 step(s)) + AHRS":
            per(lambda: (plant.advance(cmd), plant.sample())),
    }


def main() -> None:
    """Run the benchmarks and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=5.0, help="lockstep wall seconds")
    parser.add_argument("--realtime", type=float, default=0.0, metavar="S",
                        help="also fly S seconds in real time (60 for the issue's figure)")
    parser.add_argument("--watchdog", type=int, default=0, metavar="N",
                        help="also time the watchdog's detection of a stopped simulator N times")
    args = parser.parse_args()
    for watch in (False, True):
        r = asyncio.run(lockstep(args.seconds, watch))
        who = ("a ground station taking truth, attitude and status every loop" if watch
               else "default stream rates")
        print(f"lockstep, {who}: {r['rtf']:.1f}x real time ({r['sim_s']:.1f} s simulated in "
              f"{r['wall_s']:.1f} s); CPU s: " + ", ".join(f"{k} {v:.2f}"
                                                         for k, v in r["cpu"].items()))
        steps = r["sim_s"] * 76.0
        print(f"  wall per step {r['wall_s'] / steps * 1e6:.0f} us; CPU per step " + ", ".join(
            f"{k} {v / steps * 1e6:.0f} us" for k, v in r["cpu"].items()))
    for name, us in cost_split().items():
        print(f"  {name:36s}: {us:6.1f} us/step")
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
