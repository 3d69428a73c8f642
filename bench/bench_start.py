"""Start-up of the stack (issue 15, item 3): ``.venv/bin/python bench/bench_start.py``.

Prints, best of ``--repeat`` runs each (wall seconds, this interpreter):

- a bare interpreter (``python -c pass``): the floor of every process;
- the import of each process's command line (``sitl.cli`` for ``sitl serve``,
  ``autopilot.cli``, ``gcs.cli``), whole process wall time, and the largest imports
  (``-X importtime``, cumulative) of each;
- ``gcs fly paper-stabilization`` end to end (the simulator and the autopilot started,
  the flight, both stopped), and whether every run printed the same summary (the
  wall-clock fields aside).

The packages' bytecode is written first (``compileall``), as a wheel install has it:
with ``PYTHONDONTWRITEBYTECODE`` set and no ``.pyc``, every process would compile the
modules it imports again.  Target (issue 15): ``gcs fly paper-stabilization`` within 0.5 s.
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("mavlink_dialect", "airframe", "autopilot", "sitl", "gcs")
CLOCK_FIELDS = ("wall_time_s", "real_time_factor")
"""Summary fields that depend on the wall clock, left out of the comparison."""


def wall_s(args: list[str], cwd: Path, repeat: int) -> tuple[float, str]:
    """Best wall time (s) of ``python ARGS`` over ``repeat`` runs, and its last stdout."""
    best, out = float("inf"), ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True,
                           check=False)
        elapsed = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"bench_start: python {' '.join(args)} failed: "
                             f"{(r.stderr or r.stdout).strip().splitlines()[-1:]}")
        best, out = min(best, elapsed), r.stdout
    return best, out


def largest_imports(module: str, n: int) -> list[tuple[str, float]]:
    """The ``n`` top-level-ish imports of ``module`` with the largest cumulative time (s)."""
    r = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"],
                       capture_output=True, text=True, check=False, cwd=ROOT)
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


def main() -> None:
    """Measure and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3, help="runs of each (best is shown)")
    parser.add_argument("--no-compile", action="store_true", help="do not write bytecode first")
    parser.add_argument("--top", type=int, default=6, help="largest imports shown per process")
    args = parser.parse_args()
    if not args.no_compile:
        for package in PACKAGES:
            compileall.compile_dir(ROOT / package, quiet=1)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {os.cpu_count()} CPUs; "
          f"best of {args.repeat}")
    bare, _ = wall_s(["-c", "pass"], ROOT, args.repeat)
    print(f"bare interpreter: {bare:.3f} s")
    for module, what in (("sitl.cli", "sitl serve"), ("autopilot.cli", "autopilot"),
                         ("gcs.cli", "gcs")):
        t, _ = wall_s(["-c", f"import {module}"], ROOT, args.repeat)
        top = ", ".join(f"{name} {s * 1e3:.0f}" for name, s in largest_imports(module, args.top))
        print(f"{what:10s} import {module}: {t:.3f} s ({t - bare:.3f} s above the bare "
              f"interpreter); largest (ms, cumulative): {top}")
    summaries = []
    best = float("inf")
    with tempfile.TemporaryDirectory(prefix="bench-start-") as tmp:
        for _ in range(args.repeat):
            t, out = wall_s(["-m", "gcs", "fly", "paper-stabilization"], Path(tmp), 1)
            best = min(best, t)
            summary = json.loads(out)
            for key in CLOCK_FIELDS:
                summary.pop(key, None)
            summaries.append(summary)
    same = all(s == summaries[0] for s in summaries)
    settle = summaries[0].get("settle_time_s")
    print(f"gcs fly paper-stabilization end to end: best {best:.3f} s (target 0.5 s); settle "
          f"time {settle} s; same summary in every run: {same}")


if __name__ == "__main__":
    main()
