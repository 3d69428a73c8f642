"""MAV_CMD_BA_SIM_SETUP through the real stack: one running stack flies any scenario.

The property the regression runner builds on: on a stack started with seed 0, a flight
after SETUP(seed S) + RESET is, to the bit in the summary, the flight of a fresh stack
started with ``--seed S`` (noise on); so are the test stand and the rate-gyro range of
Corollary 2 (``gyro-saturation``), and the gains a file names, set by PARAM_SET in an order
that keeps Theorem 1.  ``gcs fly`` flies in the autopilot's lockstep gate, so a reference
that changes (a step, a ramp) and the pushes land at their steps and repeat too.
Refusals: DENIED with a STATUSTEXT naming the param and the rule, from the autopilot (bad
values) or relayed from the simulator (a test stand on the rigid body); without a
simulator TEMPORARILY_REJECTED.
"""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from live_stack import LiveStack
from support import free_tcp_port, free_udp_port, one_line_error, run_module, stop_process
from test_serve_models import WALL_CLOCK_KEYS, _long_offboard_loss, station

from autopilot.law import Gains
from gcs.client import GcsClient
from gcs.flight_setup import set_vehicle_gains, vehicle_gains
from mavlink_dialect import mavlink
from mavlink_dialect.statustext import StatusTextAssembler

SETUP = mavlink.MAV_CMD_BA_SIM_SETUP
NAN = math.nan
TEST_STAND_FILE = """\
name = "stand-roll-step"
duration_s = 4.0
seed = 11
noise = false
test_stand = true
[initial]
euler_deg = [10.0, -5.0, 20.0]
rates_deg_s = [30.0, 0.0, -20.0]
height_m = 3.0
[[reference]]
at_s = 1.0
roll_deg = -15.0
[[reference]]
at_s = 2.0
yaw_deg = { to = 40.0, ramp_s = 1.0 }
[[disturbance]]
at_s = 2.5
duration_s = 0.2
torque_nm = [0.0, 0.04, 0.0]
frame = "world"
[expect]
no_ground_contact = true
"""
GAINS_FILE = """\
name = "softer-gains"
duration_s = 5.0
seed = 5
[gains]
kappa = 0.05
gamma_max = [0.3, 0.3, 0.12]
[initial]
euler_deg = [-28.0, 13.0, -23.0]
[expect]
final_error_deg_max = 2.0
"""


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveStack]:
    """A lockstep stack started with the defaults: seed 0, noise on, free flight."""
    s = LiveStack(tmp_path_factory.mktemp("sim_setup_log"), lockstep=True)
    try:
        station(s.gcs_port, _long_offboard_loss)
        yield s
    finally:
        s.close()


def fly_json(scenario: str, *args: str) -> tuple[dict[str, Any], int]:
    r = run_module("gcs", "fly", scenario, "--json", "-", *args, timeout_s=180.0)
    assert r.returncode in (0, 1), r.stderr
    summary = json.loads(r.stdout)
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK_KEYS}, r.returncode


def connect(stack: LiveStack) -> list[str]:
    return ["--connect", f"udp:127.0.0.1:{stack.gcs_port}"]


@pytest.mark.timeout(600)
def test_setup_and_reset_fly_as_a_fresh_stack_with_that_seed(stack: LiveStack) -> None:
    fresh, _ = fly_json("paper-stabilization", "--seed", "7")  # its own stack, --seed 7
    on_stack, _ = fly_json("paper-stabilization", "--seed", "7", *connect(stack))
    assert on_stack == fresh  # every figure, to the bit
    seed0, _ = fly_json("paper-stabilization", *connect(stack))  # back to seed 0
    assert seed0["seed"] == 0 and seed0["final_error_deg"] != fresh["final_error_deg"]
    assert seed0["settle_time_euler_s"] == 1.539474  # the demo figure, on a reused stack


@pytest.mark.timeout(600)
def test_rate_range_and_test_stand_on_a_running_stack(stack: LiveStack,
                                                      tmp_path: Path) -> None:
    fresh, _ = fly_json("gyro-saturation")  # sitl serve --rate-range-deg-s 250,250,250
    on_stack, code = fly_json("gyro-saturation", *connect(stack))
    assert on_stack == fresh and code == 0 and on_stack["passed"] is True
    file = tmp_path / "stand.toml"
    file.write_text(TEST_STAND_FILE, encoding="utf-8")
    fresh, _ = fly_json(str(file))  # sitl serve --test-stand --no-noise --seed 11
    on_stack, _ = fly_json(str(file), *connect(stack))
    assert on_stack == fresh
    (ground,) = on_stack["expectations"]  # the translation locked: the height never moves
    assert ground["key"] == "no_ground_contact" and ground["measured"] == 3.0
    after, _ = fly_json("paper-stabilization", *connect(stack))  # the setup is undone
    assert after["settle_time_euler_s"] == 1.539474


@pytest.mark.timeout(600)
def test_file_gains_are_set_by_param_set_and_fly_as_a_started_stack(
        stack: LiveStack, tmp_path: Path) -> None:
    file = tmp_path / "gains.toml"
    file.write_text(GAINS_FILE, encoding="utf-8")
    fresh, fresh_code = fly_json(str(file))  # autopilot started with --kappa ... --gamma-max
    try:
        on_stack, code = fly_json(str(file), *connect(stack))
        assert (on_stack["kappa"], on_stack["gamma_max_nm"]) == (0.05, [0.3, 0.3, 0.12])
        assert on_stack == fresh and code == fresh_code == 0
    finally:
        station(stack.gcs_port, _paper_gains)
    assert station(stack.gcs_port, vehicle_gains) == Gains.paper()


async def _paper_gains(client: GcsClient) -> None:
    await set_vehicle_gains(client, Gains.paper())


def test_vehicle_overrides_are_refused_with_connect(tmp_path: Path) -> None:
    file = tmp_path / "heavy.toml"
    file.write_text('duration_s = 1.0\n[vehicle.body]\nmass_kg = 0.5\n', encoding="utf-8")
    r = run_module("gcs", "fly", str(file), "--connect", "udp:127.0.0.1:9")
    assert r.returncode == 2
    assert "vehicle: --connect flies a running vehicle, whose airframe cannot change" \
        in one_line_error(r)


async def _setup(client: GcsClient, *params: float) -> tuple[int, list[str]]:
    texts: list[str] = []
    assembler = StatusTextAssembler()

    def keep(msg: Any) -> None:
        if (got := assembler.add(msg)) is not None:
            texts.append(got[1])

    client.subscribe("STATUSTEXT", keep)
    result = await client.command_long(SETUP, (*params, *[NAN] * 7)[:7], timeout_s=10.0,
                                       retries=1)
    await asyncio.sleep(0.3)  # the simulator's text comes with its ACK
    return result, texts


@pytest.mark.timeout(120)
def test_refusals_name_the_param(stack: LiveStack) -> None:
    result, texts = station(stack.gcs_port, lambda c: _setup(c, 7, 0, 0.5))
    assert result == mavlink.MAV_RESULT_DENIED
    assert "setup refused: param3 (noise) must be 0 (off) or 1 (on), got 0.5 " \
        "(NaN keeps a value)" in texts
    result, texts = station(stack.gcs_port, lambda c: _setup(c, NAN, NAN, NAN, NAN, 3.0))
    assert result == mavlink.MAV_RESULT_DENIED
    assert any("param5 (roll rate-gyro range)" in t for t in texts)
    result, texts = station(stack.gcs_port, lambda c: _setup(c, 3, 0))  # stored, harmless
    assert result == mavlink.MAV_RESULT_ACCEPTED
    assert any(t.startswith("sim: setup for the next reset: seed 3") for t in texts), texts


@pytest.mark.timeout(120)
def test_test_stand_is_refused_by_the_rigid_body_simulator(tmp_path: Path) -> None:
    rigid = LiveStack(tmp_path, lockstep=True, sim_args=["--model", "rigid-body"])
    try:
        result, texts = station(rigid.gcs_port, lambda c: _setup(c, NAN, NAN, NAN, 1.0))
    finally:
        rigid.close()
    assert result == mavlink.MAV_RESULT_DENIED
    assert "sim: setup rejected: param4 (test stand) locks the quadrotor's translation; " \
        "the rigid body has none" in texts


@pytest.mark.timeout(120)
def test_without_a_simulator_it_is_temporarily_rejected() -> None:
    gcs_port = free_udp_port()
    autopilot = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--sim", f"tcp:127.0.0.1:{free_tcp_port()}",
         "--gcs-port", str(gcs_port), "--gcs-local-port", "0", "--api-port",
         str(free_udp_port()), "--api-local-port", "0", "--no-log"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        result, texts = station(gcs_port, lambda c: _setup(c, 7, 0, 1, 0, 0, 0, 0))
    finally:
        stop_process(autopilot)
    assert result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert "setup refused: no simulator link" in texts
