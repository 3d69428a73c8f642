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
import math
import os
import signal
import statistics
import time
import timeit
from collections.abc import Sequence
from typing import Any

import numpy as np

import sitl.stack
from airframe.vehicle import load_vehicle
from autopilot.controller import AttitudeController
from autopilot.law import BoundedLaw, Gains
from autopilot.streams import LinkKind, StreamTable
from gcs.client import GcsClient
from mavlink_dialect import mavlink
from mavlink_dialect.links import BatchedLink, encode_frame, make_codec
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.plant import Plant
from sitl.stack import Stack

WATCHED = (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
           mavlink.MAVLINK_MSG_ID_BA_CONTROLLER_STATUS,
           mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS)
"""What ``gcs fly`` asks for every loop (gcs/fly.py)."""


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


async def lockstep(seconds: float, watch: bool) -> dict[str, Any]:
    """Fly armed in lockstep for ``seconds`` of wall time; return the measured figures.

    With ``watch`` the ground station asks for what ``gcs fly`` asks for (:data:`WATCHED`:
    ground truth, attitude, controller status and motors every loop).  Without, the default
    stream rates.
    """
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=True,
                  sim_args=["--init-euler-deg", "-28,13,-23"])
    await stack.start()
    try:
        await client.wait_heartbeat(20)
        if watch:
            for msg_id in WATCHED:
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


class _Kept(BatchedLink):
    """A transport double that counts what it is given (no socket)."""

    def __init__(self, name: str) -> None:
        super().__init__(name, 1, 1)
        self.frames = 0

    def send_batch(self, frames: list[bytes]) -> None:
        self.frames += len(frames)

    def send_bytes(self, frame: bytes) -> None:
        self.frames += 1

    @property
    def connected(self) -> bool:
        return True


def autopilot_step_split(steps: int = 3000, watch: bool = True) -> dict[str, float]:
    """In-process cost (us) of the autopilot's lockstep step, without sockets.

    The real :class:`~autopilot.app.Autopilot` (not started) with a GCS link taking
    :data:`WATCHED` every loop (``watch``; else the default rates) and an offboard link at
    its default rates; each step feeds
    the simulator's frames of one period (HIL_SENSOR every other one, HIL_STATE_QUATERNION,
    ATTITUDE_QUATERNION) through the link's parser: decode, control step, actuators,
    streams and their batches.  The best chunk of 100 steps (us per step).
    """
    from airframe.vehicle import load_vehicle as load
    from autopilot.app import Autopilot, AutopilotConfig
    from mavlink_dialect import fastcodec

    async def run() -> dict[str, float]:
        ap = Autopilot(AutopilotConfig(vehicle=load(), lockstep=True))
        loop_us = round(ap.period_s * 1e6)
        gcs, api = _Kept("gcs"), _Kept("api")
        ap.ground.add(gcs, StreamTable(LinkKind.NORMAL, loop_period_us=loop_us))
        ap.ground.add(api, StreamTable(LinkKind.ONBOARD, loop_period_us=loop_us))
        for m in WATCHED if watch else ():
            ap.ground.table(gcs).set_rate_hz(m, math.inf)
        sim = _Kept("sim")
        ap.sim.link = sim  # type: ignore[assignment]
        ap.core.state.armed = True
        codec = make_codec(1, 25)
        parser = fastcodec.StreamParser(make_codec(1, 1))
        q = [0.99, 0.05, -0.08, 0.02]
        frames = []
        for k in range(steps):
            t = 1_000_000 + k * loop_us
            out = b""
            if k % 2 == 0:
                out += encode_frame(codec, mavlink.MAVLink_hil_sensor_message(
                    t, 0, 0, 0, 0, 0, 0, 0, 0, 0, 955.98, 0.0, 498.0, 11.8, 0x1A00, 0))
            out += encode_frame(codec, mavlink.MAVLink_hil_state_quaternion_message(
                t, q, 0.1, -0.2, 0.3, 473977420, 85455940, 498_000, 12, -3, 4, 12, 12, 5, -7,
                -998))
            out += encode_frame(codec, mavlink.MAVLink_attitude_quaternion_message(
                t // 1000, *q, 0.1, -0.2, 0.3, [0, 0, 0, 0]))
            frames.append(out)
        chunk = 100  # best chunk of steps: robust to a machine shared with other work
        t_parse = t_step = math.inf
        on = ap.sim.on_message
        for start in range(0, steps, chunk):
            t0 = time.perf_counter()
            msgs = [parser.parse(f) for f in frames[start:start + chunk]]
            t_parse = min(t_parse, (time.perf_counter() - t0) / len(msgs))
            t0 = time.perf_counter()
            for batch in msgs:
                for m in batch:
                    on(m)
                gcs.flush()
                api.flush()
            t_step = min(t_step, (time.perf_counter() - t0) / len(msgs))
        what = "gcs fly streams" if watch else "default streams"
        return {f"{what}: decode the simulator's frames": t_parse * 1e6,
                f"{what}: sample -> step, actuators, streams": t_step * 1e6,
                f"{what}: frames sent per step": (gcs.frames + api.frames + sim.frames) / steps}

    return asyncio.run(run())


def payload_split(steps: int = 5000) -> dict[str, float]:
    """Telemetry of one step on two links: pymavlink against payloads packed once (us).

    The four messages ``gcs fly`` asks for plus ATTITUDE_TARGET, built from the same
    fields, framed for a GCS link and an offboard link (each its own sequence numbers);
    bytes checked identical.
    """
    from mavlink_dialect import fastcodec

    q = [0.99, 0.05, -0.08, 0.02]
    m = mavlink
    msgs = [m.MAVLink_hil_state_quaternion_message(123_456_789, q, 0.1, -0.2, 0.3, 473977420,
                                                   85455940, 498_000, 12, -3, 4, 12, 12, 5,
                                                   -7, -998),
            m.MAVLink_attitude_quaternion_message(123_456, *q, 0.1, -0.2, 0.3, [0, 0, 0, 0]),
            m.MAVLink_attitude_target_message(123_456, 7, q, 0.0, 0.0, 0.0, 0.58),
            m.MAVLink_ba_controller_status_message(123_456_789, [0.01, -0.02, 0.003],
                                                   [0.01, -0.02, 0.003], 0, 0, 0.075, 0.0123,
                                                   0.013158, 0.0131, 0.0133, 1e-5, 0, 760, 0),
            m.MAVLink_actuator_output_status_message(123_456_789, 4, [0.7] * 4 + [0.0] * 28)]
    fields = [(type(x), fastcodec.payload_packer(x.msgname), [getattr(x, f) for f in
                                                              x.fieldnames]) for x in msgs]
    links = [make_codec(1, 1), make_codec(1, 1)]
    fast_links = [make_codec(1, 1), make_codec(1, 1)]
    slow_frames = [encode_frame(c, cls(*v)) for c in links for cls, _, v in fields]
    fast_frames = [encode_frame(c, p) for c in fast_links
                   for p in [pk(*v) for _, pk, v in fields]]
    assert slow_frames == fast_frames, "bytes differ"

    def slow() -> None:
        built = [cls(*v) for cls, _, v in fields]
        for c in links:
            for x in built:
                encode_frame(c, x)

    def fast() -> None:
        built = [pk(*v) for _, pk, v in fields]
        for c in fast_links:
            for x in built:
                encode_frame(c, x)

    frame_payload = fastcodec.frame_payload
    shared_links = [make_codec(1, 1), make_codec(1, 1)]
    assert [frame_payload(c, p) for c in shared_links
            for p in [pk(*v) for _, pk, v in fields]] == slow_frames, "bytes differ"

    def shared() -> None:  # as ground_stations.send_streams frames them
        built = [pk(*v) for _, pk, v in fields]
        for c in shared_links:
            for x in built:
                frame_payload(c, x)

    s_us = min(timeit.repeat(slow, number=steps, repeat=5)) / steps * 1e6
    f_us = min(timeit.repeat(fast, number=steps, repeat=5)) / steps * 1e6
    h_us = min(timeit.repeat(shared, number=steps, repeat=5)) / steps * 1e6
    return {"5 messages x 2 links, pymavlink (build + encode)": s_us,
            "5 messages x 2 links, payloads packed once": f_us,
            "5 messages x 2 links, payloads, frame_payload": h_us,
            "ratio pymavlink / frame_payload": s_us / h_us}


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
    configs = [w for w in (False, True) if args.only is None or args.only == ("watch" if w
                                                                             else "default")]
    results: dict[bool, list[dict[str, Any]]] = {w: [] for w in configs}
    for _ in range(max(1, args.runs)):
        for watch in configs:
            results[watch].append(asyncio.run(lockstep(args.seconds, watch)))
    for watch in configs:
        runs = results[watch]
        who = ("a ground station taking truth, attitude, status and motors every loop"
               if watch else "default stream rates")
        r = sorted(runs, key=lambda x: x["rtf"])[len(runs) // 2]
        rtfs = ", ".join(f"{x['rtf']:.1f}x" for x in runs)
        print(f"lockstep, {who}: median {statistics.median(x['rtf'] for x in runs):.1f}x real "
              f"time (runs: {rtfs}; median run {r['sim_s']:.1f} s simulated in "
              f"{r['wall_s']:.1f} s); CPU s: " + ", ".join(f"{k} {v:.2f}"
                                                         for k, v in r["cpu"].items()))
        steps = r["sim_s"] * 76.0
        print(f"  wall per step {r['wall_s'] / steps * 1e6:.0f} us; CPU per step " + ", ".join(
            f"{k} {v / steps * 1e6:.0f} us" for k, v in r["cpu"].items()))
    for name, us in cost_split().items():
        print(f"  {name:36s}: {us:6.1f} us/step")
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
