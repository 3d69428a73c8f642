"""The README's MAVSDK scripts run against the stack: MAVSDK 4 native and mavsdk-grpc.

Each script (``examples/``, shown whole in the README) connects where PX4's offboard API
listens, arms, holds a roll in OFFBOARD until it is reached, stops offboard and disarms,
against a real simulator and autopilot in real time (MAVSDK works on the wall clock).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from sitl.processes import free_udp_port
from sitl.stack import StackThread

pytestmark = pytest.mark.timeout(90)

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ("mavsdk_offboard_native.py", "mavsdk_offboard_grpc.py")


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_readme_shows_the_script_as_it_is(script: str) -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert (ROOT / "examples" / script).read_text(encoding="utf-8") in blocks, \
        f"README.md does not show examples/{script} as it is"


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_script_flies_the_roll_step(script: str) -> None:
    if script.endswith("grpc.py"):
        pytest.importorskip("mavsdk_grpc")
    stack = StackThread(gcs_port=free_udp_port(), lockstep=False,
                        sim_args=["--altitude-m", "300"])
    try:
        r = subprocess.run(
            [sys.executable, str(ROOT / "examples" / script), "--connect",
             f"udpin://127.0.0.1:{stack.stack.api_port}", "--roll-deg", "15"],
            capture_output=True, text=True, timeout=60)
    finally:
        stack.close()
    assert r.returncode == 0, r.stdout + r.stderr
    match = re.search(r"roll reached: ([-\d.]+) deg \(asked 15.0 deg\)", r.stdout)
    assert match is not None, r.stdout
    assert abs(float(match.group(1)) - 15.0) <= 2.0
