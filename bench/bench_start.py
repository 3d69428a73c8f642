"""Start-up of the stack (issue 15, item 3): ``.venv/bin/python bench/bench_start.py``.

Prints, best of ``--repeat`` runs each (wall seconds, this interpreter):

- a bare interpreter (``python -c pass``): the floor of every process;
- each process's command line: ``--help`` of ``sitl``, ``autopilot`` and ``gcs`` (the
  parser built, nothing run), whole process wall time, whether numpy was imported, and the
  largest imports (``-X importtime``, cumulative) of the import of each command line;
- ``gcs fly paper-stabilization`` end to end (the simulator and the autopilot started,
  the flight, both stopped): wall time, and the CPU time of the whole process tree
  (``RUSAGE_CHILDREN``), and whether every run printed the same summary (the wall-clock
  fields aside).

``--base DIR``: a copy of the packages (e.g. taken before a change) is measured beside
this tree, run for run alternated, so that both see the same load; ``--spawn``: this tree
also with ``BA_FORK_START=0`` (children spawned instead of forked, ``sitl/forked.py``).
``--timeline``: one run of each under ``strace -f`` (when installed; it slows every system
call it traces, so its times are longer than the bench's) prints when each process was
started (spawned, or forked: a forked child is known by its first line), its imports done
(its first line), the simulator listening and connected, the first step, the release
(armed), the last step, the children stopped and the summary written.

The packages' bytecode is written first (``compileall``), as a wheel install has it:
with ``PYTHONDONTWRITEBYTECODE`` set and no ``.pyc``, every process would compile the
modules it imports again.  Target (issue 15): ``gcs fly paper-stabilization`` within 0.5 s.
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("mavlink_dialect", "airframe", "autopilot", "sitl", "gcs")
CLOCK_FIELDS = ("wall_time_s", "real_time_factor")
"""Summary fields that depend on the wall clock, left out of the comparison."""
FLY = ["-m", "gcs", "fly", "paper-stabilization"]
NUMPY_PROBE = ("import runpy, sys\nsys.argv = [{prog!r}, '--help']\n"
               "try:\n    runpy.run_module({prog!r}, run_name='__main__')\n"
               "except SystemExit:\n    pass\n"
               "print('numpy' in sys.modules, file=sys.stderr)")


def _env(tree: Path) -> dict[str, str]:
    """The environment that runs the packages of ``tree`` (this tree: unchanged).

    The commands run in ``tree`` (or a folder of their own): ``python -c`` puts its working
    folder first on the path.
    """
    env = dict(os.environ)
    if tree != ROOT:
        env["PYTHONPATH"] = str(tree)
    return env


def timed(args: list[str], tree: Path, cwd: Path, extra_env: dict[str, str] | None = None
          ) -> tuple[float, float, str]:
    """Wall time (s), CPU time of the process tree (s) and stdout of ``python ARGS``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, *args], cwd=cwd, env=_env(tree) | (extra_env or {}),
                       capture_output=True,
                       text=True, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"bench_start: python {' '.join(args)} failed: "
                         f"{(r.stderr or r.stdout).strip().splitlines()[-1:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, r.stdout


def best_wall(args: list[str], tree: Path, repeat: int) -> float:
    """Best wall time (s) of ``python ARGS`` over ``repeat`` runs."""
    return min(timed(args, tree, tree)[0] for _ in range(repeat))


def largest_imports(module: str, n: int, tree: Path) -> list[tuple[str, float]]:
    """The ``n`` top-level-ish imports of ``module`` with the largest cumulative time (s)."""
    r = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"],
                       capture_output=True, text=True, check=False, cwd=tree, env=_env(tree))
    rows = []
    for line in r.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, name = line.split("|")
        if not cumulative.strip().isdigit():
            continue
        depth = (len(name) - len(name.lstrip())) // 2
        if depth <= 2:
            rows.append((name.strip(), int(cumulative) * 1e-6))
    rows = [r for r in rows if r[0] != module]
    return sorted(rows, key=lambda r: -r[1])[:n]


def imports_numpy(prog: str, tree: Path) -> bool:
    """Whether ``python -m PROG --help`` imports numpy."""
    r = subprocess.run([sys.executable, "-c", NUMPY_PROBE.format(prog=prog)],
                       capture_output=True, text=True, check=False, cwd=tree, env=_env(tree))
    return r.stderr.strip().splitlines()[-1] == "True"


Variant = tuple[str, Path, tuple[str, ...], dict[str, str]]
"""A way of running ``gcs fly``: its name, the tree of packages, extra options, extra
environment."""


def fly_runs(variants: list[Variant], repeat: int
             ) -> dict[str, list[tuple[float, float, float, dict]]]:
    """``repeat`` runs of ``gcs fly paper-stabilization`` per variant, the variants alternated.

    Each run: wall time, CPU of the process tree, the flight's own wall time (the summary's
    ``wall_time_s``: release to end), the summary without its wall-clock fields.
    """
    runs: dict[str, list[tuple[float, float, float, dict]]] = {v[0]: [] for v in variants}
    with tempfile.TemporaryDirectory(prefix="bench-start-") as tmp:
        for _ in range(repeat):
            for label, tree, extra, env in variants:
                wall, cpu, out = timed([*FLY, *extra], tree, Path(tmp), env)
                summary = json.loads(out)
                flight = float(summary["wall_time_s"])
                for key in CLOCK_FIELDS:
                    summary.pop(key, None)
                runs[label].append((wall, cpu, flight, summary))
    return runs


TRACE_SYSCALLS = ("execve,clone,clone3,fork,vfork,bind,listen,connect,accept4,kill,write,"
                  "sendmsg,sendto")
_LINE = re.compile(r"^(\d+) +(\d+):(\d+):(\d+\.\d+) (.*)$")
_EXITED = re.compile(r"si_pid=(\d+),.*si_utime=(\d+).*si_stime=(\d+)")


def _joined(lines: list[str]) -> list[str]:
    """The trace's lines, each ``<unfinished ...>`` call completed by its ``resumed`` part."""
    pending: dict[str, int] = {}
    out: list[str] = []
    for line in lines:
        pid = line.split(" ", 1)[0]
        if line.endswith("<unfinished ...>"):
            pending[pid] = len(out)
            out.append(line.removesuffix("<unfinished ...>"))
        elif "resumed>" in line and pid in pending:
            out[pending.pop(pid)] += line.split("resumed>", 1)[1]
        else:
            out.append(line)
    return out


def timeline(tree: Path) -> list[tuple[float, str]]:
    """Milestones (s since the exec of ``gcs``) of one ``gcs fly`` under strace."""
    with tempfile.TemporaryDirectory(prefix="bench-start-trace-") as tmp:
        out = Path(tmp) / "trace"
        subprocess.run(["strace", "-f", "--seccomp-bpf", "-tt", "-s", "48", "-e",
                        f"trace={TRACE_SYSCALLS}", "-o", str(out), sys.executable, *FLY],
                       cwd=tmp, env=_env(tree), capture_output=True, check=True)
        lines = _joined(out.read_text().splitlines())
    events: list[tuple[float, str]] = []
    roles: dict[str, str] = {}
    t0 = None
    sim_fd = None
    last_step = None
    stopping = False
    gcs_sent = False
    for line in lines:
        m = _LINE.match(line)
        if m is None:
            continue
        pid, rest = m.group(1), m.group(5)
        t = int(m.group(2)) * 3600 + int(m.group(3)) * 60 + float(m.group(4))
        if t0 is None:
            t0, roles[pid] = t, "gcs"
        rel = t - t0
        if rest.startswith("execve(") and "-m\", \"sitl\"" in rest:
            roles[pid] = "simulator"
            events.append((rel, "simulator spawned"))
        elif rest.startswith("execve(") and "-m\", \"autopilot\"" in rest:
            roles[pid] = "autopilot"
            events.append((rel, "autopilot spawned"))
        elif roles.get(pid) == "gcs" and rest.startswith(("clone(", "clone3(", "fork(",
                                                          "vfork(")) \
                and "CLONE_THREAD" not in rest:
            events.append((rel, "gcs: clone of a child (forked; a spawned one then execs)"))
        if pid not in roles and rest.startswith("write(1, \"sitl serve: listening"):
            roles[pid] = "simulator"  # forked: known by its first line
        elif pid not in roles and rest.startswith("write(1, \"autopilot: system"):
            roles[pid] = "autopilot"
        exited = _EXITED.search(rest) if "SIGCHLD" in rest else None
        if exited and roles.get(exited.group(1)) in ("simulator", "autopilot"):
            ticks = int(exited.group(2)) + int(exited.group(3))  # clock ticks: 10 ms
            events.append((rel, f"{roles[exited.group(1)]} exited: CPU "
                                f"{ticks / os.sysconf('SC_CLK_TCK'):.2f} s in all"))
        role = roles.get(pid)
        if role is None:
            continue
        if rest.startswith("write(1, \"sitl serve: listening"):
            events.append((rel, "simulator: imports done, listening"))
        elif rest.startswith("write(1, \"autopilot: system"):
            events.append((rel, "autopilot: imports done, links open"))
        elif role == "simulator" and rest.startswith("accept4(") and "= " in rest:
            sim_fd = rest.rsplit("= ", 1)[1].strip()
            events.append((rel, "simulator: autopilot connected"))
        elif role == "simulator" and sim_fd and not stopping \
                and rest.startswith(f"write({sim_fd}, "):
            if last_step is None:
                events.append((rel, "first step (first sample sent)"))
            if "released at" in rest:
                events.append((rel, "released (armed)"))
            last_step = rel
        elif role == "gcs" and rest.startswith("kill(") and "SIGTERM" in rest:
            if last_step is not None and not stopping:
                events.append((last_step, "last step"))
            stopping = True
            events.append((rel, "gcs: SIGTERM to a child"))
        elif role == "gcs" and rest.startswith("bind(") and "htons(0)" not in rest:
            events.append((rel, "gcs: its link bound (the port given to the autopilot)"))
        elif role == "gcs" and rest.startswith(("sendmsg(", "sendto(")) and not gcs_sent:
            gcs_sent = True
            events.append((rel, "gcs: first message to the vehicle (imports done)"))
        elif role == "gcs" and rest.startswith("write(1, \"{"):
            events.append((rel, "gcs: summary written"))
    events.append((t - t0, "last process exited"))
    return sorted(events)


def main() -> None:
    """Measure and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3, help="runs of each (best is shown)")
    parser.add_argument("--no-compile", action="store_true", help="do not write bytecode first")
    parser.add_argument("--top", type=int, default=6, help="largest imports shown per process")
    parser.add_argument("--base", metavar="DIR", type=Path, action="append", default=[],
                        help="also measure the packages in DIR (the path before a change; "
                        "repeatable)")
    parser.add_argument("--timeline", action="store_true",
                        help="one run of each under strace: when each step happened")
    parser.add_argument("--fly-only", action="store_true", help="only gcs fly end to end")
    parser.add_argument("--shm", action="store_true",
                        help="also gcs fly --shm (this tree): the children over shared memory")
    parser.add_argument("--spawn", action="store_true",
                        help="also gcs fly with BA_FORK_START=0 (this tree): children spawned "
                        "(exec) instead of forked")
    args = parser.parse_args()
    trees = [ROOT, *(b.resolve() for b in args.base)]
    name = {ROOT: "this tree"} | {t: f"base {t}" for t in trees[1:]}
    if not args.no_compile:
        for tree in trees:
            for package in PACKAGES:
                compileall.compile_dir(tree / package, quiet=1)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {os.cpu_count()} CPUs; "
          f"best of {args.repeat}")
    if not args.fly_only:
        print(f"bare interpreter: {best_wall(['-c', 'pass'], ROOT, args.repeat):.3f} s")
        for tree in trees:
            for prog, module in (("sitl", "sitl.cli"), ("autopilot", "autopilot.cli"),
                                 ("gcs", "gcs.cli")):
                t = best_wall(["-m", prog, "--help"], tree, args.repeat)
                top = ", ".join(f"{n} {s * 1e3:.0f}"
                                for n, s in largest_imports(module, args.top, tree))
                print(f"{name[tree]}: python -m {prog} --help {t:.3f} s, numpy imported: "
                      f"{imports_numpy(prog, tree)}; import {module} largest (ms, "
                      f"cumulative): {top}")
    variants: list[Variant] = [(name[t], t, (), {}) for t in trees]
    if args.spawn:
        variants.append((f"{name[ROOT]} BA_FORK_START=0", ROOT, (), {"BA_FORK_START": "0"}))
    if args.shm:
        variants.append((f"{name[ROOT]} --shm", ROOT, ("--shm",), {}))
    runs = fly_runs(variants, args.repeat)
    first = runs[name[ROOT]][0][3]
    for label, *_ in variants:
        best = min(runs[label], key=lambda r: r[0])
        same = all(r[3] == first for r in runs[label])
        print(f"{label}: gcs fly paper-stabilization end to end: best {best[0]:.3f} s (runs "
              f"{', '.join(f'{r[0]:.3f}' for r in runs[label])}; target 0.5 s); in the best: "
              f"flight {best[2]:.3f} s, the rest (start, stop) {best[0] - best[2]:.3f} s; "
              f"CPU of the process tree {min(r[1] for r in runs[label]):.3f} s (least); "
              f"settle_time_euler_s {best[3].get('settle_time_euler_s')}; same summary as "
              f"this tree's first run in every run: {same}")
    load = os.getloadavg()
    print(f"load average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    if args.timeline:
        if shutil.which("strace") is None:
            print("timeline: strace is not installed")
            return
        for tree in trees:
            print(f"timeline of {name[tree]} (under strace, s since gcs was started):")
            for rel, what in timeline(tree):
                print(f"  {rel:7.3f}  {what}")


if __name__ == "__main__":
    main()
