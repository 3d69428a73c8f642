"""Persistent stacks against one process per flight: 20 scenario files of 10 s each.

Side by side in one run, on the same 20 files (initial attitudes, seeds and gains vary):

- ``python -m gcs regress DIR --jobs 1``: one worker, one persistent lockstep stack
  (reset and set up over MAVLink between flights);
- ``python -m gcs regress DIR --jobs 2``: two workers, a stack each;
- ``python -m gcs fly FILE`` 20 times: each starts and stops its simulator and autopilot.

No plots or reports are written by any of them (``--report`` adds one PNG per flight
to the regress runs).  Prints the wall times and the ratio of the separate processes to
each regress run (issue 13's target: the persistent runner at least 3x faster).

    .venv/bin/python bench/bench_regress.py [--files 20] [--duration 10]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def write_files(folder: Path, count: int, duration_s: float) -> list[Path]:
    """``count`` scenario files of ``duration_s`` each, all different, all constant reference."""
    files = []
    for i in range(count):
        roll, pitch, yaw = (i * 7) % 50 - 25, (i * 3) % 20 - 10, (i * 11) % 40 - 20
        kappa = "\n[gains]\nkappa = 0.06\n" if i % 4 == 3 else "\n"
        path = folder / f"case-{i:02d}.toml"
        path.write_text(f'name = "bench-{i:02d}"\nduration_s = {duration_s}\nseed = {i}\n'
                        f"{kappa}[initial]\neuler_deg = [{roll}.0, {pitch}.0, {yaw}.0]\n"
                        "height_m = 50.0\n[expect]\ntorque_bound_violations = 0\n"
                        "no_ground_contact = true\n")
        files.append(path)
    return files


def timed(args: list[str]) -> float:
    """Wall time (s) of one command; fails loudly if it could not fly."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"{' '.join(args)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=20)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s per file")
    opts = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-regress-") as tmp:
        folder = Path(tmp) / "scenarios"
        folder.mkdir()
        files = write_files(folder, opts.files, opts.duration)
        flown_s = opts.files * opts.duration
        rows = []
        for jobs in (1, 2):
            wall = timed(["-m", "gcs", "regress", str(folder), "--jobs", str(jobs)])
            rows.append((f"gcs regress --jobs {jobs}", wall))
        t0 = time.perf_counter()
        for file in files:
            timed(["-m", "gcs", "fly", str(file), "--json", str(Path(tmp) / "s.json")])
        separate = time.perf_counter() - t0
        rows.append((f"{opts.files} x gcs fly FILE", separate))
    print(f"{opts.files} scenario files x {opts.duration:g} s simulated "
          f"({flown_s:g} s in all), lockstep over MAVLink")
    print(f"{'run':28} {'wall s':>8} {'sim s / wall s':>15} {'separate / this':>16}")
    for name, wall in rows:
        print(f"{name:28} {wall:8.2f} {flown_s / wall:15.1f} {separate / wall:16.2f}")


if __name__ == "__main__":
    main()
