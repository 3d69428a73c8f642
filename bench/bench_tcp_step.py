"""Where a lockstep step over TCP spends its CPU: ``.venv/bin/python bench/bench_tcp_step.py``.

Starts ``sitl serve --lockstep`` and ``autopilot --lockstep`` (:class:`sitl.stack.Stack`),
arms the vehicle from a ground station in this process, and over ``--seconds`` of wall
time prints per control step: wall time, CPU of the simulator, the autopilot and this
process (the ground station), their voluntary and involuntary context switches
(``/proc/PID/status``) and, with ``--strace``, the system calls of each child by name
(``strace -c -f -p PID`` attached for the window; strace slows the children, so the
real-time factor of a ``--strace`` run is not the figure).  ``--watch`` asks for what
``gcs fly`` asks for every loop; ``--perf`` runs ``perf stat`` on both children instead.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import signal
import subprocess
import time
from typing import Any

from bench_loop import arm_watching, sim_time_s

from gcs.client import GcsClient
from mavlink_dialect.reply_spin import SPIN_ENV
from sitl.stack import Stack

STEPS_PER_S = 76.0


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def switches(pid: int) -> tuple[int, int]:
    """Voluntary and involuntary context switches of a process, all its threads."""
    vol = inv = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/status") as fh:
            text = fh.read()
        vol += int(re.search(r"^voluntary_ctxt_switches:\s+(\d+)", text, re.M).group(1))
        inv += int(re.search(r"^nonvoluntary_ctxt_switches:\s+(\d+)", text, re.M).group(1))
    return vol, inv


def _strace_table(text: str) -> dict[str, int]:
    calls: dict[str, int] = {}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) >= 5 and parts[-1].isidentifier() and parts[3].isdigit():
            calls[parts[-1]] = int(parts[3])
    return calls


async def measure(seconds: float, watch: bool, tool: str | None,
                  pin: bool = False) -> dict[str, Any]:
    """Fly armed in lockstep for ``seconds``; the figures per step (see the module doc)."""
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=True,
                  sim_args=["--init-euler-deg", "-28,13,-23"])
    await stack.start()
    tracers: dict[str, subprocess.Popen[str]] = {}
    try:
        await arm_watching(client, watch)
        assert stack.sim and stack.autopilot
        pids = {"simulator": stack.sim.process.pid, "autopilot": stack.autopilot.process.pid}
        if pin:
            for cpu, pid in enumerate(pids.values()):
                for tid in os.listdir(f"/proc/{pid}/task"):
                    os.sched_setaffinity(int(tid), {cpu % (os.cpu_count() or 1)})
        for name, pid in pids.items():
            if tool == "strace":
                cmd = ["strace", "-c", "-f", "-p", str(pid)]
            elif tool == "record":
                cmd = ["perf", "record", "-q", "-F", "2999", "-o", f"/tmp/perf-{name}.data",
                       "-p", str(pid)]
            elif tool == "perf":
                cmd = ["perf", "stat", "-e", "task-clock,context-switches,cpu-migrations,"
                       "page-faults,cycles,instructions", "-p", str(pid)]
            else:
                continue
            tracers[name] = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
        if tracers:
            await asyncio.sleep(0.3)  # attached
        t0 = await sim_time_s(client)
        cpu0 = {k: cpu_seconds(p) for k, p in pids.items()}
        sw0 = {k: switches(p) for k, p in pids.items()}
        me0 = time.process_time()
        w0 = time.perf_counter()
        await asyncio.sleep(seconds)
        wall = time.perf_counter() - w0
        me = time.process_time() - me0
        cpu = {k: cpu_seconds(p) - cpu0[k] for k, p in pids.items()}
        sw = {k: tuple(a - b for a, b in zip(switches(p), sw0[k], strict=True))
              for k, p in pids.items()}
        t1 = await sim_time_s(client)
        loadavg = open("/proc/loadavg").read().split()[0]
        reports = {}
        for name, proc in tracers.items():
            proc.send_signal(signal.SIGINT)
            reports[name] = proc.communicate(timeout=10)[1]
    finally:
        client.close()
        await stack.stop()
    return {"sim_s": t1 - t0, "wall_s": wall, "cpu": cpu, "gcs_cpu": me, "switches": sw,
            "reports": reports, "loadavg": loadavg}


def main() -> None:
    """Run one measurement and print it."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--watch", action="store_true", help="what gcs fly asks for")
    parser.add_argument("--strace", action="store_true", help="count system calls")
    parser.add_argument("--perf", action="store_true", help="perf stat of the children")
    parser.add_argument("--record", action="store_true",
                        help="perf record of each child into /tmp/perf-NAME.data")
    parser.add_argument("--pin", action="store_true",
                        help="pin the simulator to CPU 0 and the autopilot to CPU 1")
    parser.add_argument("--compare", action="store_true",
                        help="alternate runs without the reply spin (BA_TCP_SPIN_US=0, the "
                        "old path) and with it")
    parser.add_argument("--runs", type=int, default=1)
    args = parser.parse_args()
    tool = ("strace" if args.strace else "perf" if args.perf else "record" if args.record
            else None)
    spins = ("0", os.environ.get(SPIN_ENV, "")) if args.compare else (None,)
    for _ in range(args.runs):
        for spin in spins:
            if spin is not None:
                os.environ[SPIN_ENV] = spin
            report(asyncio.run(measure(args.seconds, args.watch, tool, args.pin)), args, tool,
                   "" if spin is None else "old path (no spin): " if spin == "0"
                   else "new path (spin): ")


def report(r: dict[str, Any], args: argparse.Namespace, tool: str | None, label: str) -> None:
    """Print one measurement."""
    steps = r["sim_s"] * STEPS_PER_S
    print(f"{label}{'gcs fly streams' if args.watch else 'default streams'}: "
          f"{r['sim_s'] / r['wall_s']:.1f}x real time, {steps:.0f} steps, load {r['loadavg']}")
    print(f"  wall per step {r['wall_s'] / steps * 1e6:.0f} us; CPU per step: " + ", ".join(
        f"{k} {v / steps * 1e6:.0f} us" for k, v in r["cpu"].items())
          + f", ground station (this process) {r['gcs_cpu'] / steps * 1e6:.0f} us")
    print("  context switches per step (voluntary/involuntary): " + ", ".join(
        f"{k} {v[0] / steps:.2f}/{v[1] / steps:.2f}" for k, v in r["switches"].items()))
    for name, text in r["reports"].items():
        if tool == "strace":
            calls = _strace_table(text)
            print(f"  {name} system calls per step: " + ", ".join(
                f"{c} {n / steps:.2f}" for c, n in sorted(calls.items(), key=lambda x: -x[1])
                if n / steps >= 0.01))
        elif tool == "perf":
            print(f"  {name} perf stat:\n{text}")




if __name__ == "__main__":
    main()
