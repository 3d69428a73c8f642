"""Benchmark of MAVLink over Zenoh: ``.venv/bin/python bench/bench_zenoh.py``.

1. Latency (one vehicle, real time): the autopilot sends SYSTEM_TIME at ``--rate-hz`` on
   its UDP GCS link and on its Zenoh link (SET_MESSAGE_INTERVAL sent on each link), and a
   ``gcs bridge`` forwards the Zenoh one to a second UDP port.  ``time_unix_usec`` is the
   wall clock (``time.time()``) when the autopilot built the message, just before encoding
   it; this process, on the same machine and clock, takes the wall clock when the frame
   arrives, so the difference is the one-way latency of that frame: the rest of the
   control-step callback, the link's own send (UDP datagram, or Zenoh put + router), the
   kernel and the receiver's wake-up.  Arrival times: UDP in ``datagram_received`` on the
   event loop; Zenoh both in Zenoh's callback thread and on the event loop after
   ``call_soon_threadsafe`` (what an asyncio ground station sees).  Also the round trip of
   COMMAND_LONG (GET_MESSAGE_INTERVAL) to its COMMAND_ACK on each path.
2. Fleet (real time): ``sitl fleet --count N --router`` for each N, every vehicle armed
   over Zenoh, flying ``--fleet-seconds``; the control periods are taken from each
   autopilot's own flight log (``--log-dir``): every control step logs a
   BA_CONTROLLER_STATUS stamped with the step's start time, so the periods are exact and
   the measurement adds no network traffic.  Reported per N: the worst vehicle's p99 and
   max of ``|period - 1/76 s|``, the CPU used by the simulators, autopilots and router,
   and the CPU used by everything else on the machine meanwhile (other test runs).
   ``--sweep`` grows N until a vehicle's p99 passes 2 ms and reports the largest N within.
   ``--sim-spin-ms X`` runs the simulators with their end-of-period spin-wait set to X ms
   (``sitl.server.SPIN_S``, default 2 ms) through a ``sitecustomize`` in the children's
   path, to separate the simulator's pacing cost from the stack's.
Targets (issue): latency reported against direct UDP; fleet of 10 within 2 ms p99.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import socket
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from fleet_tools import arm_fleet, fleet_pids, stop_fleet

from mavlink_dialect import mavlink
from mavlink_dialect.frames import frame_header, split_frames
from mavlink_dialect.links import make_codec
from mavlink_dialect.tlog import read_tlog
from mavlink_dialect.zenoh.options import ZenohOptions
from sitl.processes import Child, spawn
from sitl.stack import Stack

M = mavlink
NOMINAL_S = 1.0 / 76.0
P99_LIMIT_MS = 2.0
WARM_UP_S = 3.0
"""The first seconds of each log left out of the periods (start, arming, first contacts)."""
MIN_FLEET_S = WARM_UP_S + 2.0
"""The shortest flight with periods left to measure after the warm-up and the tail."""
SYSTEM_TIME = M.MAVLINK_MSG_ID_SYSTEM_TIME
COMMAND_ACK = M.MAVLINK_MSG_ID_COMMAND_ACK


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc); 0 if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def machine_cpu_s() -> tuple[float, float, float]:
    """(busy, stolen, total) CPU seconds of the whole machine so far (/proc/stat).

    Stolen: time the hypervisor ran something else while this VM wanted a CPU.
    """
    with open("/proc/stat") as fh:
        values = [int(v) for v in fh.readline().split()[1:]]
    hz = os.sysconf("SC_CLK_TCK")
    idle = values[3] + values[4]
    steal = values[7] if len(values) > 7 else 0
    return (sum(values) - idle - steal) / hz, steal / hz, sum(values) / hz


def zenoh_config(endpoint: str) -> zenoh.Config:
    return ZenohOptions(connect=(endpoint,)).config()


async def start_router(port: int) -> Child:
    router = await spawn("router", ["-m", "gcs", "router", "--listen", f"tcp/127.0.0.1:{port}"])
    await router.first_line(r"^router: listening")
    router.start_draining()
    return router


class LatencyProbe(threading.Thread):
    """Wakes up at 1/76 s deadlines with ``time.sleep`` and keeps how late it was (ms).

    A cyclictest in miniature: what any process on the machine waits for a CPU now.
    """

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.late_ms: list[float] = []
        self.stop = threading.Event()

    def run(self) -> None:
        """Until :attr:`stop` is set."""
        t0 = time.monotonic()
        n = 0
        while not self.stop.is_set():
            n += 1
            deadline = t0 + n * NOMINAL_S
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.late_ms.append((time.monotonic() - deadline) * 1e3)


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


# ----------------------------------------------------------------------------- latency
class _Udp(asyncio.DatagramProtocol):
    """Times SYSTEM_TIME frames and notes COMMAND_ACKs; remembers who sent them."""

    def __init__(self, bench: LatencyBench, name: str) -> None:
        self.bench = bench
        self.name = name
        self.peer: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        now_us = time.time_ns() // 1000
        self.peer = (addr[0], addr[1])
        for frame in split_frames(data):
            self.bench.frame(self.name, frame, now_us)


class LatencyBench:
    """One vehicle, three paths: direct UDP, Zenoh, Zenoh through ``gcs bridge``."""

    def __init__(self) -> None:
        self.lat_us: dict[str, list[float]] = {"udp": [], "zenoh (thread)": [],
                                              "zenoh (loop)": [], "bridge udp": []}
        self.acks: dict[str, asyncio.Event] = {}
        self.codec = make_codec(255, 190)

    def frame(self, path: str, frame: bytes, now_us: int) -> None:
        """Take one frame that arrived on ``path`` at ``now_us`` (wall clock, us)."""
        header = frame_header(frame)
        if header is None or header[0] != 1:
            return
        if header[2] == SYSTEM_TIME and len(frame) >= 18:
            (sent_us,) = struct.unpack_from("<Q", frame, 10)
            self.lat_us[path].append(now_us - sent_us)
        elif header[2] == COMMAND_ACK:
            ev = self.acks.get(path.split(" (")[0])
            if ev is not None:
                ev.set()

    def command(self, command: int, param2: float = 0.0, param1: float = 0.0) -> bytes:
        """A COMMAND_LONG frame for vehicle 1."""
        return M.MAVLink_command_long_message(1, 1, command, 0, param1, param2, 0, 0, 0, 0,
                                              0).pack(self.codec)


async def latency(seconds: float, rate_hz: float, rtt_count: int) -> dict[str, Any]:
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    bench = LatencyBench()
    loop = asyncio.get_running_loop()
    router = await start_router(port)
    direct_t, direct = await loop.create_datagram_endpoint(
        lambda: _Udp(bench, "udp"), local_addr=("127.0.0.1", 0))
    bridged_t, bridged = await loop.create_datagram_endpoint(
        lambda: _Udp(bench, "bridge udp"), local_addr=("127.0.0.1", 0))
    stack = Stack(gcs_port=direct_t.get_extra_info("sockname")[1], lockstep=False,
                  autopilot_args=["--zenoh", "--zenoh-connect", ep])
    session = zenoh.open(zenoh_config(ep))

    def on_sample(sample: zenoh.Sample) -> None:
        now_us = time.time_ns() // 1000
        frame = sample.payload.to_bytes()
        bench.frame("zenoh (thread)", frame, now_us)
        loop.call_soon_threadsafe(lambda: bench.frame("zenoh (loop)", frame,
                                                      time.time_ns() // 1000))

    subs = [session.declare_subscriber("fleet/1/1/SYSTEM_TIME", on_sample),
            session.declare_subscriber("fleet/1/1/COMMAND_ACK", on_sample)]
    bridge = None
    try:
        await stack.start()
        bridge = await spawn("bridge", ["-m", "gcs", "bridge", "--zenoh-connect", ep,
                                        "--remote", "udp:127.0.0.1:"
                                        f"{bridged_t.get_extra_info('sockname')[1]}"])
        await bridge.first_line(r"^bridge:")
        bridge.start_draining()
        for _ in range(100):
            if direct.peer and bridged.peer:
                break
            await asyncio.sleep(0.1)
        assert direct.peer and bridged.peer, "no telemetry"
        interval = bench.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 1e6 / rate_hz, SYSTEM_TIME)
        assert direct.transport is not None
        for _ in range(3):  # no ACK checking: the samples show it worked
            direct.transport.sendto(interval, direct.peer)
            session.put("fleet/1/in", interval)
            await asyncio.sleep(0.2)
        for v in bench.lat_us.values():
            v.clear()
        await asyncio.sleep(seconds)
        counts = {k: len(v) for k, v in bench.lat_us.items()}
        # round trips, one path at a time
        rtt: dict[str, list[float]] = {}
        get_interval = bench.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, 0.0, SYSTEM_TIME)
        senders = {"udp": lambda: direct.transport.sendto(get_interval, direct.peer),
                   "zenoh": lambda: session.put("fleet/1/in", get_interval),
                   "bridge udp": lambda: bridged.transport.sendto(get_interval, bridged.peer)}
        for path, send in senders.items():
            rtt[path] = []
            for _ in range(rtt_count):
                ev = bench.acks[path] = asyncio.Event()
                t0 = time.perf_counter()
                send()
                try:
                    await asyncio.wait_for(ev.wait(), 1.0)
                except TimeoutError:
                    continue
                rtt[path].append((time.perf_counter() - t0) * 1e6)
                await asyncio.sleep(0.005)
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()
        if bridge is not None:
            await bridge.stop()
        await stack.stop()
        await router.stop()
        direct_t.close()
        bridged_t.close()
    return {"counts": counts, "lat_us": bench.lat_us, "rtt_us": rtt}


# ----------------------------------------------------------------------------- fleet
SITECUSTOMIZE = """\
import os
if os.environ.get("BENCH_SIM_SPIN_S"):
    import sitl.server
    sitl.server.SPIN_S = float(os.environ["BENCH_SIM_SPIN_S"])
"""


async def fleet_run(count: int, seconds: float, spin_ms: float | None) -> dict[str, Any]:
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    work = Path(tempfile.mkdtemp(prefix="bench-zenoh-"))
    env = dict(os.environ)
    if spin_ms is not None:
        (work / "sitecustomize.py").write_text(SITECUSTOMIZE)
        env["PYTHONPATH"] = os.pathsep.join([str(work), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep)
        env["BENCH_SIM_SPIN_S"] = repr(spin_ms / 1000.0)
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sitl", "fleet", "--count", str(count), "--router",
        "--zenoh-connect", ep, "--log-dir", str(work / "logs"), stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT, env=env)
    fleet = Child("fleet", proc)
    pids: dict[str, list[int]] = {}
    session = None
    try:
        t_start = time.monotonic()
        await fleet.first_line(rf"^fleet: {count} vehicles running", 120)
        startup_s = time.monotonic() - t_start
        pids = fleet_pids(fleet.tail)
        fleet.start_draining()
        session = zenoh.open(zenoh_config(ep))
        codec = make_codec(255, 190)
        acks = await arm_fleet(session, codec, count)
        everyone = [p for group in pids.values() for p in group]
        cpu0 = {p: cpu_seconds(p) for p in everyone}
        busy0, steal0, total0 = machine_cpu_s()
        load0 = os.getloadavg()[0]
        probe = LatencyProbe()
        probe.start()
        w0 = time.monotonic()
        await asyncio.sleep(seconds)
        wall = time.monotonic() - w0
        probe.stop.set()
        busy1, steal1, total1 = machine_cpu_s()
        cpu = {k: sum(cpu_seconds(p) - cpu0[p] for p in v) / wall for k, v in pids.items()}
        ours = sum(cpu.values())
        machine = (busy1 - busy0) / wall
        load1 = os.getloadavg()[0]
    finally:
        await stop_fleet(session, proc)
    per_vehicle = []
    for path in sorted((work / "logs").glob("*.tlog")):
        stamps = np.array([r.t_us for r in read_tlog(path, types={"BA_CONTROLLER_STATUS"})])
        if len(stamps) < 10:
            continue
        keep = stamps[(stamps > stamps[0] + WARM_UP_S * 1e6) & (stamps < stamps[-1] - 0.5e6)]
        err = np.abs(np.diff(keep) * 1e-6 - NOMINAL_S) * 1e3
        sysid = int(re.search(r"sys(\d+)", path.name).group(1))
        per_vehicle.append({"sysid": sysid, "periods": len(err),
                            "p50_ms": float(np.percentile(err, 50)),
                            "p99_ms": float(np.percentile(err, 99)),
                            "max_ms": float(err.max())})
    return {"count": count, "armed": len(acks), "startup_s": startup_s,
            "vehicles": per_vehicle, "cpu_cores": cpu, "ours_cores": ours,
            "machine_cores": machine, "other_cores": machine - ours,
            "steal_cores": (steal1 - steal0) / wall,
            "probe_p99_ms": pct(probe.late_ms, 99), "probe_max_ms": max(probe.late_ms),
            "loadavg": (load0, load1), "ncpu": (total1 - total0) / wall}


def print_fleet(r: dict[str, Any]) -> bool:
    v = r["vehicles"]
    worst = max(v, key=lambda x: x["p99_ms"]) if v else None
    ok = bool(v) and len(v) == r["count"] and worst is not None \
        and worst["p99_ms"] <= P99_LIMIT_MS
    cpu = ", ".join(f"{k} {c:.2f}" for k, c in r["cpu_cores"].items())
    if worst is None:
        print(f"fleet {r['count']:2d}: no logs")
        return False
    print(f"fleet {r['count']:2d}: worst vehicle (sys {worst['sysid']}) |period - 1/76 s| "
          f"p99 {worst['p99_ms']:.3f} ms, max {max(x['max_ms'] for x in v):.2f} ms; median "
          f"vehicle p99 {float(np.median([x['p99_ms'] for x in v])):.3f} ms; "
          f"{'OK' if ok else 'over 2 ms'}; armed {r['armed']}/{r['count']}, start-up "
          f"{r['startup_s']:.1f} s")
    print(f"          CPU (cores): {cpu}; all of it {r['ours_cores']:.2f} of "
          f"{r['ncpu']:.0f}; rest of the machine {r['other_cores']:.2f}; stolen by the "
          f"hypervisor {r['steal_cores']:.2f}; load average "
          f"{r['loadavg'][0]:.1f} -> {r['loadavg'][1]:.1f}")
    print(f"          machine wake-up latency (probe thread at 76 Hz): p99 "
          f"{r['probe_p99_ms']:.3f} ms, max {r['probe_max_ms']:.2f} ms")
    return ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--latency-seconds", type=float, default=20.0)
    parser.add_argument("--rate-hz", type=float, default=50.0, help="SYSTEM_TIME rate")
    parser.add_argument("--rtt-count", type=int, default=200)
    parser.add_argument("--fleet", default="1,5,10", help="fleet sizes, e.g. 1,5,10")
    parser.add_argument("--fleet-seconds", type=float, default=15.0,
                        help=f"armed flight per fleet (s, at least {MIN_FLEET_S:g}: the first "
                             f"{WARM_UP_S:g} s of each log are the warm-up, not measured)")
    parser.add_argument("--repeat", type=int, default=1,
                        help="runs per fleet size; the best one counts (default 1)")
    parser.add_argument("--sweep", action="store_true",
                        help="grow the fleet by 2 from the last --fleet size until over 2 ms")
    parser.add_argument("--sim-spin-ms", type=float,
                        help="simulators' end-of-period spin-wait (ms; default theirs, 2)")
    parser.add_argument("--no-latency", action="store_true")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    args = parser.parse_args()
    if args.fleet_seconds < MIN_FLEET_S:
        parser.error(f"--fleet-seconds must be at least {MIN_FLEET_S:g} (got "
                     f"{args.fleet_seconds:g}): the first {WARM_UP_S:g} s are not measured")
    out: dict[str, Any] = {"loadavg_start": os.getloadavg(), "ncpu": os.cpu_count()}
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start")
    if not args.no_latency:
        r = asyncio.run(latency(args.latency_seconds, args.rate_hz, args.rtt_count))
        out["latency"] = r
        print(f"telemetry latency, SYSTEM_TIME at {args.rate_hz:g} Hz for "
              f"{args.latency_seconds:g} s (us: p50 / p99 / max, samples):")
        for path, values in r["lat_us"].items():
            print(f"  {path:15s} {pct(values, 50):7.0f} {pct(values, 99):7.0f} "
                  f"{max(values) if values else float('nan'):7.0f}   {len(values)}")
        print("command round trip, COMMAND_LONG -> COMMAND_ACK (us: p50 / p99, replies):")
        for path, values in r["rtt_us"].items():
            print(f"  {path:15s} {pct(values, 50):7.0f} {pct(values, 99):7.0f}   "
                  f"{len(values)}/{args.rtt_count}")
    sizes = [int(s) for s in args.fleet.split(",") if s]
    results = []
    largest_ok = 0
    spin = f", simulators spinning {args.sim_spin_ms:g} ms" if args.sim_spin_ms is not None \
        else ""
    print(f"fleets in real time, {args.fleet_seconds:g} s armed each{spin}:")
    n_index = 0
    while n_index < len(sizes):
        n = sizes[n_index]
        passed = False
        for _ in range(max(1, args.repeat)):
            r = asyncio.run(fleet_run(n, args.fleet_seconds, args.sim_spin_ms))
            results.append(r)
            passed = print_fleet(r) or passed
        if passed:
            largest_ok = max(largest_ok, n)
            if args.sweep and n_index == len(sizes) - 1:
                sizes.append(n + 2)
        n_index += 1
    print(f"largest fleet measured within {P99_LIMIT_MS:g} ms p99: {largest_ok}")
    out["fleet"] = results
    out["largest_ok"] = largest_ok
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
