"""Start-up cost (issue 15, item 3): the autopilot's command line imports no numpy, scipy or
matplotlib (numpy alone was 55-70 ms of every start), asserted on ``sys.modules`` of a fresh
interpreter; the figures themselves are in bench/bench_start.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("numpy", "scipy", "matplotlib")


def _loaded_after(code: str) -> list[str]:
    """The HEAVY modules (and their submodules) in ``sys.modules`` after running *code*."""
    probe = (f"{code}\nimport json, sys\n"
             f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})))")
    r = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True,
                       timeout=60, check=False)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("code", [
    "import autopilot.app",
    "import autopilot.cli",
    # What the autopilot does before its loop: the vehicle file (inertia check), the law.
    "from airframe.vehicle import load_vehicle; from autopilot.law import BoundedLaw, Gains\n"
    "load_vehicle()",
])
def test_autopilot_start_imports_no_numpy(code: str) -> None:
    assert _loaded_after(code) == []


def test_the_probe_sees_numpy_when_it_is_used() -> None:
    # The batch forms still use numpy, imported where they run.
    loaded = _loaded_after("from autopilot import quaternion as q\nq.from_euler_zyx(0.1, 0.2, 0.3)")
    assert "numpy" in loaded
