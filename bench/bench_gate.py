"""Benchmark of the lockstep gate: ``.venv/bin/python bench/bench_gate.py``.

1. Cost: lockstep steps per second (simulated seconds per wall second x 76) of an armed
   vehicle watched as ``gcs fly`` watches it (ground truth, attitude, controller status
   and motors every loop), without and with a ground station in the gate
   (MAV_CMD_BA_GCS_LOCKSTEP; the client answers every BA_LOCKSTEP), and the CPU seconds
   of each process.
2. Determinism (``--flights N``, default 3): one stack, N flights reset between of the
   same script (a push of torque at 0.3 s after the release, sent "now" in reaction to the
   telemetry, and a 20 deg roll step from 0.5 s), while ``--burn K`` processes spin (default
   2); without the gate the script reacts to the ground truth as it arrives, with the gate
   to each step's BA_LOCKSTEP.  Prints each flight's settle time, final error and whether
   its time series equal the first flight's to the bit.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import numpy as np

from airframe.vehicle import load_vehicle
from autopilot import modes
from gcs.client import GcsClient
from gcs.command_tools import do_set_mode_params
from gcs.fly import hover_thrust, reset_vehicle
from mavlink_dialect import mavlink
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.metrics import geodesic_error_deg, settle_time_s
from sitl.scenarios import Scenario
from sitl.stack import Stack

VEHICLE = load_vehicle()
RATE_HZ = VEHICLE.ahrs.rate_hz
PERIOD_US = 1e6 / RATE_HZ
WATCHED = (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
           mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
           mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS)
STEPS, ROLL_STEP, PUSH_STEP = 228, 38, 23  # 3 s; 0.5 s; the first step at or after 0.3 s
START = Scenario(name="gate", description="", duration_s=STEPS / RATE_HZ,
                 init_euler_deg=(-10.0, 5.0, 0.0), altitude_m=10.0)


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def sim_time_s(client: GcsClient) -> float:
    """The simulator's time (s), from the next ground truth the autopilot forwards."""
    return (await client.wait_message("HIL_STATE_QUATERNION", 10.0)).time_usec * 1e-6


async def started(client: GcsClient) -> Stack:
    stack = Stack(gcs_port=client.local[1], lockstep=True, sim_args=["--test-stand"])
    await stack.start()
    await client.wait_heartbeat(20)
    for msg_id in WATCHED:
        await client.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1000))
    await client.wait_message("HIL_STATE_QUATERNION", 20.0)  # the simulator is connected
    return stack


async def cost(seconds: float, gate: bool) -> dict[str, Any]:
    """Steps per second and CPU seconds over ``seconds`` of wall time, armed."""
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = await started(client)
    try:
        if gate:
            assert await client.join_lockstep() == mavlink.MAV_RESULT_ACCEPTED
        while await client.arm() != mavlink.MAV_RESULT_ACCEPTED:
            await asyncio.sleep(0.1)
        await asyncio.sleep(0.2)
        assert stack.sim and stack.autopilot
        pids = {"simulator": stack.sim.process.pid, "autopilot": stack.autopilot.process.pid,
                "gcs": os.getpid()}
        t0 = await sim_time_s(client)
        cpu0 = {k: cpu_seconds(p) for k, p in pids.items()}
        w0 = time.perf_counter()
        await asyncio.sleep(seconds)
        t1 = await sim_time_s(client)
        wall = time.perf_counter() - w0
        cpu = {k: cpu_seconds(p) - cpu0[k] for k, p in pids.items()}
        if gate:
            await client.leave_lockstep()
    finally:
        client.close()
        await stack.stop()
    return {"steps_s": (t1 - t0) * RATE_HZ / wall, "rtf": (t1 - t0) / wall, "cpu": cpu}


def roll_q(deg: float) -> tuple[float, float, float, float]:
    half = math.radians(deg) / 2
    return (math.cos(half), math.sin(half), 0.0, 0.0)


async def flight(client: GcsClient, gate: bool) -> dict[str, Any]:
    """One scripted flight after a reset; its arrays and figures."""
    await reset_vehicle(client, START)
    assembler = StatusTextAssembler()
    released: list[int] = []
    t0: list[int] = []
    states: dict[int, tuple[float, ...]] = {}
    done = asyncio.Event()

    def on_text(msg: Any) -> None:
        got = assembler.add(msg)
        if got is not None and "released at t=" in got[1] and not released:
            released.append(round(float(got[1].split("t=")[1].split()[0]) * 1e6))

    def react(t: int) -> None:
        if not t0 and released:
            t0.append(min(states, key=lambda s: abs(s - released[0])) if not gate else t)
        n = -1 if not t0 else round((t - t0[0]) / PERIOD_US)
        client.set_attitude_target(roll_q(20.0 if n + 1 >= ROLL_STEP else 0.0),
                                   hover_thrust(VEHICLE))
        if n + 1 == PUSH_STEP:
            client.disturbance((0.0, 0.06, 0.0), duration_s=0.1)
        if n >= STEPS:
            done.set()

    def on_state(msg: Any) -> None:
        states[int(msg.time_usec)] = (*msg.attitude_quaternion, msg.rollspeed, msg.pitchspeed,
                                      msg.yawspeed)
        if not gate:
            react(int(msg.time_usec))

    undo = [client.subscribe("STATUSTEXT", on_text),
            client.subscribe("HIL_STATE_QUATERNION", on_state)]
    if gate:
        undo.append(client.subscribe("BA_LOCKSTEP", lambda m: react(int(m.time_usec))))
    try:
        if gate:
            assert await client.join_lockstep() == mavlink.MAV_RESULT_ACCEPTED
        for _ in range(3):
            await client.wait_message("HIL_STATE_QUATERNION", 10.0)
        assert await client.command_long(mavlink.MAV_CMD_DO_SET_MODE, do_set_mode_params(
            modes.FlightMode.OFFBOARD)) == mavlink.MAV_RESULT_ACCEPTED
        assert await client.arm() == mavlink.MAV_RESULT_ACCEPTED
        await asyncio.wait_for(done.wait(), 120.0)
        if gate:
            await client.leave_lockstep()
        await client.arm(False)
    finally:
        for u in undo:
            u()
    times = sorted(t for t in states if t >= t0[0])[:STEPS + 1]
    rows = np.array([states[t] for t in times])
    q_ref = np.array([roll_q(20.0 if n >= ROLL_STEP else 0.0) for n in range(len(times))])
    err = geodesic_error_deg(rows[:, :4], q_ref)
    t_s = np.arange(len(times)) / RATE_HZ
    after = t_s >= ROLL_STEP / RATE_HZ
    return {"rows": rows, "settle_s": settle_time_s(t_s[after], err[after] > 5.0),
            "final_deg": float(err[-1])}


async def determinism(flights: int, gate: bool) -> list[dict[str, Any]]:
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = await started(client)
    try:
        return [await flight(client, gate) for _ in range(flights)]
    finally:
        client.close()
        await stack.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time of each cost run")
    parser.add_argument("--repeats", type=int, default=3, help="cost runs of each kind")
    parser.add_argument("--flights", type=int, default=3, help="flights of each determinism run")
    parser.add_argument("--burn", type=int, default=2, help="CPU-spinning processes meanwhile")
    args = parser.parse_args()
    print(f"cost: lockstep, armed, watched as gcs fly does, {args.seconds:g} s each, "
          f"{args.repeats} runs alternated (the load of the machine moves them all)")
    runs: dict[bool, list[dict[str, Any]]] = {False: [], True: []}
    for _ in range(args.repeats):
        for gate in (False, True):
            r = asyncio.run(cost(args.seconds, gate))
            runs[gate].append(r)
            cpu = ", ".join(f"{k} {v:.2f}" for k, v in r["cpu"].items())
            print(f"  {'gate' if gate else 'no gate':8s} {r['steps_s']:7.0f} steps/s "
                  f"({r['rtf']:5.1f}x real time); CPU s: {cpu}")
    median = {g: statistics.median(r["steps_s"] for r in runs[g]) for g in runs}
    print(f"  median: no gate {median[False]:.0f} steps/s, gate {median[True]:.0f} steps/s "
          f"({median[True] / median[False]:.2f} of it)")
    if args.flights <= 0:
        return
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
               for _ in range(args.burn)]
    try:
        print(f"determinism: {args.flights} flights on one stack, {args.burn} CPU burners")
        for gate in (False, True):
            runs = asyncio.run(determinism(args.flights, gate))
            first = runs[0]["rows"]
            for i, r in enumerate(runs):
                same = r["rows"].shape == first.shape and np.array_equal(r["rows"], first)
                settle = "never" if r["settle_s"] is None else f"{r['settle_s']:.3f} s"
                print(f"  {'gate' if gate else 'no gate':8s} flight {i + 1}: settle {settle}, "
                      f"final {r['final_deg']:.4f} deg, equal to flight 1: {same}")
    finally:
        for p in burners:
            p.kill()
            p.wait()


if __name__ == "__main__":
    main()
