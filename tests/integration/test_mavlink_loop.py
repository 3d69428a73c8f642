"""Integration tests of the MAVLink loop: simulator and autopilot as real processes.

Every test runs ``python -m sitl serve`` and ``python -m autopilot`` (through
:class:`sitl.stack.Stack`, or ``python -m gcs fly`` which starts them itself) over real
sockets on 127.0.0.1 with free ports.  Nothing of ours is mocked: the ground station is
:class:`gcs.client.GcsClient`, the reference runs are :func:`sitl.simulation.simulate` and
``python -m sitl simulate``.  Processes are stopped in ``finally`` blocks, and the
autouse fixture :func:`reap_children` kills (by pid) whatever this test process started
and left behind, even when a test times out.

Sample times are ``round(k * 1e6 / 76)`` us: the sample index of a ``time_usec`` is
recovered with :func:`sample_index`, which also checks that the time is on that grid.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import gc
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from airframe.vehicle import DEFAULT_VEHICLE_FILE, load_vehicle
from autopilot import quaternion as quat
from autopilot.law import BoundedLaw, Gains
from gcs.client import GcsClient
from gcs.fly import LOCKSTEP_OFFBOARD_TIMEOUT_S, fly, simulator_args
from mavlink_dialect import mavlink
from mavlink_dialect.fields import text_of
from mavlink_dialect.statustext import StatusTextAssembler
from mavlink_dialect.tlog import read_tlog
from sitl.metrics import summarize
from sitl.processes import Child, free_udp_port, spawn
from sitl.scenario_files import load_scenario_file
from sitl.scenarios import SCENARIOS, Scenario
from sitl.simulation import Trajectory, simulate
from sitl.stack import Stack

_M = mavlink
VEHICLE = load_vehicle()
GAINS = Gains.paper()
RATE_HZ = VEHICLE.ahrs.rate_hz
PERIOD_S = VEHICLE.control_period_s
PERIOD_US = 1e6 / RATE_HZ
SEED = 0
SIM_COMP = 25  # the simulator's component id (MAV_COMP_ID_USER1)
EVERY_LOOP_US = 1000  # an interval below the control period: every loop
CLI_TIMEOUT_S = 50.0


def note(key: str, value: Any) -> None:
    """Print a measured figure (run with -s to see them)."""
    print(f"[figure] {key} = {value}", file=sys.stderr)


def sample_index(time_usec: int) -> int:
    """k such that ``time_usec == round(k * 1e6 / 76)``; fails when off the grid."""
    k = round(time_usec / PERIOD_US)
    assert round(k * PERIOD_US) == time_usec, f"time_usec {time_usec} is not a sample time"
    return k


def assert_consecutive(indices: Sequence[int], what: str) -> None:
    """Each index is the previous one plus one: no lost and no duplicated step."""
    assert len(indices) >= 2, f"{what}: too few samples ({len(indices)})"
    steps = np.diff(np.asarray(indices))
    bad = np.flatnonzero(steps != 1)
    assert bad.size == 0, (
        f"{what}: {bad.size} breaks in the sample sequence, first at k={indices[bad[0]]} -> "
        f"{indices[bad[0] + 1]} (steps seen: {sorted(set(steps.tolist()))})")


def angle_between_deg(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Geodesic angle between rows of two (N, 4) unit quaternions: 2 asin |vec(qa* (x) qb)|."""
    q_a = np.asarray(q_a, dtype=float)
    q_b = np.asarray(q_b, dtype=float)
    conj = q_a * np.array([1.0, -1.0, -1.0, -1.0])
    prod = quat.multiply_batch(conj, q_b)
    s = np.minimum(np.linalg.norm(prod[:, 1:], axis=1), 1.0)
    return np.degrees(2.0 * np.arcsin(s))


def f32(values: Sequence[float]) -> np.ndarray:
    return np.asarray(values, dtype=np.float32).astype(float)


def euler_q(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, ...]:
    q = quat.from_euler_zyx(math.radians(roll_deg), math.radians(pitch_deg),
                            math.radians(yaw_deg))
    return tuple(float(c) for c in q)


# ----------------------------------------------------------------------------- processes
def _proc_ppid(pid: int) -> int | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # "pid (comm) state ppid ...": comm may contain spaces and parentheses.
    return int(stat.rsplit(")", 1)[1].split()[1])


def proc_cmdline(pid: int) -> list[str]:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    args = [a.decode(errors="replace") for a in raw.split(b"\0") if a]
    if len(args) == 1 and " " in args[0]:  # a forked child's line, set as setproctitle does
        args = args[0].split(" ")
    return args


def all_pids() -> list[int]:
    return [int(p) for p in os.listdir("/proc") if p.isdigit()]


def children_of(pid: int) -> list[int]:
    return [p for p in all_pids() if _proc_ppid(p) == pid]


def descendants_of(pid: int) -> list[int]:
    out: list[int] = []
    todo = [pid]
    while todo:
        kids = children_of(todo.pop())
        out.extend(kids)
        todo.extend(kids)
    return out


def pids_with_args(*needle: str) -> list[int]:
    """Live processes whose argument list contains ``needle`` as consecutive arguments."""
    n = len(needle)
    found = []
    for pid in all_pids():
        if pid == os.getpid():
            continue
        args = proc_cmdline(pid)
        if any(tuple(args[i:i + n]) == needle for i in range(len(args) - n + 1)):
            found.append(pid)
    return found


@pytest.fixture(autouse=True)
def reap_children() -> Iterator[None]:
    """Safety net: kill, by pid, every process this test started and did not stop."""
    yield
    gc.collect()  # finalise this test's asyncio objects here, not in a later test
    left = descendants_of(os.getpid())
    for pid in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)
            os.kill(pid, signal.SIGKILL)
    if left:
        print(f"[reaper] killed leftover processes {left}", file=sys.stderr)


def cont(child: Child | None) -> None:
    """SIGCONT a child that a test may have stopped (before it is asked to stop)."""
    if child is not None and child.process.returncode is None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(child.process.pid, signal.SIGCONT)


@contextlib.asynccontextmanager
async def running_stack(*, lockstep: bool, log_dir: Path | None = None,
                        sim_args: Sequence[str] = ()) -> AsyncIterator[tuple[Stack, GcsClient]]:
    """A simulator + autopilot for one GcsClient; everything stopped on the way out."""
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=lockstep, sim_args=list(sim_args),
                  log_dir=None if log_dir is None else str(log_dir))
    try:
        await stack.start()
        await client.wait_heartbeat(20.0)
        yield stack, client
    finally:
        client.close()
        cont(stack.autopilot)
        cont(stack.sim)
        await stack.stop()


async def arm(client: GcsClient, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        result = await client.arm(True)
        if result == _M.MAV_RESULT_ACCEPTED:
            return
        assert result == _M.MAV_RESULT_TEMPORARILY_REJECTED, f"arming: result {result}"
        assert time.monotonic() < deadline, "arming still refused"
        await asyncio.sleep(0.05)


async def set_interval(client: GcsClient, msg_id: int, interval_us: float) -> None:
    result = await client.command_long(_M.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us))
    assert result == _M.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL {msg_id}: result {result}"


async def request_message(client: GcsClient, msg_id: int, kind: str,
                          timeout_s: float = 2.0) -> Any:
    """MAV_CMD_REQUEST_MESSAGE: the ``kind`` message that follows its ACCEPTED ack."""
    loop = asyncio.get_running_loop()
    fut: asyncio.Future[Any] = loop.create_future()
    acked = False

    def take(msg: Any) -> None:
        nonlocal acked
        if fut.done():
            return
        if msg.get_type() == "COMMAND_ACK" and msg.command == _M.MAV_CMD_REQUEST_MESSAGE:
            if msg.result != _M.MAV_RESULT_ACCEPTED:
                fut.set_exception(AssertionError(f"REQUEST_MESSAGE {msg_id}: {msg.result}"))
            acked = True
        elif acked and msg.get_type() == kind:
            fut.set_result(msg)

    undo = client.subscribe("*", take)
    try:
        client.send(_M.MAVLink_command_long_message(
            client.target_system, client.target_component, _M.MAV_CMD_REQUEST_MESSAGE, 0,
            float(msg_id), 0, 0, 0, 0, 0, 0))
        return await asyncio.wait_for(fut, timeout_s)
    finally:
        undo()


async def set_param(client: GcsClient, name: str, value: float) -> None:
    waiter = asyncio.create_task(client.wait_message(
        "PARAM_VALUE", 3.0, lambda m: m.param_id.split("\x00")[0] == name))
    await asyncio.sleep(0)
    client.send(_M.MAVLink_param_set_message(client.target_system, 1, name.encode(), value,
                                             _M.MAV_PARAM_TYPE_REAL32))
    echo = await waiter
    assert echo.param_value == pytest.approx(value, rel=1e-6), f"{name} not set"


class TextLog:
    """Every STATUSTEXT received (MAVLink 2 chunks joined), with a way to wait for one."""

    def __init__(self, client: GcsClient) -> None:
        self.texts: list[str] = []
        self.changed = asyncio.Event()
        self._assembler = StatusTextAssembler()
        client.subscribe("STATUSTEXT", self._take)

    def _take(self, msg: Any) -> None:
        got = self._assembler.add(msg)
        if got is not None:
            self.texts.append(got[1])
            self.changed.set()

    async def wait(self, contains: str, timeout_s: float, start: int = 0) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            for text in self.texts[start:]:
                if contains in text:
                    return text
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no STATUSTEXT containing {contains!r} within "
                                     f"{timeout_s} s; got {self.texts[start:]}")
            self.changed.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.changed.wait(), left)


# ----------------------------------------------------------------------------- runs
def sim_args_for(scenario: Scenario, seed: int = SEED) -> list[str]:
    """The simulator options ``gcs fly`` gives for ``scenario`` (initial state, seed)."""
    return simulator_args(scenario, seed=seed)


_FLIGHTS: dict[str, tuple[Trajectory, list[str]]] = {}


async def fly_in_process(scenario: Scenario) -> tuple[Trajectory, list[str]]:
    """``gcs.fly.fly`` against a lockstep Stack, called as ``gcs fly`` calls it.

    Returns the trajectory and the STATUSTEXTs received; one flight per scenario (the
    result is plain data, shared by the tests that read it).
    """
    if scenario.name in _FLIGHTS:
        return _FLIGHTS[scenario.name]
    client = await GcsClient(("127.0.0.1", 0)).open()
    texts = TextLog(client)
    stack = Stack(gcs_port=client.local[1], lockstep=True, sim_args=sim_args_for(scenario))
    try:
        await stack.start()
        traj = await fly(client, scenario, VEHICLE, GAINS, seed=SEED, noise=True,
                         lockstep=True, offboard_timeout_s=LOCKSTEP_OFFBOARD_TIMEOUT_S)
    finally:
        client.close()
        await stack.stop()
    _FLIGHTS[scenario.name] = (traj, texts.texts)
    return traj, texts.texts


def aligned(flown: Trajectory, ref: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample indices common to both runs and the rows of each (aligned on time)."""
    k_fly = np.rint(flown.t_s * RATE_HZ).astype(int)
    k_ref = np.rint(ref.t_s * RATE_HZ).astype(int)
    assert np.allclose(flown.t_s, k_fly * PERIOD_S, atol=1e-6), "flown samples off the grid"
    assert len(np.unique(k_fly)) == len(k_fly), "duplicated samples in the flight"
    return np.intersect1d(k_fly, k_ref, return_indices=True)


def run_cli(*args: str, timeout: float = CLI_TIMEOUT_S,
            stdin_text: str | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          timeout=timeout, input=stdin_text,
                          stdin=None if stdin_text is not None else subprocess.DEVNULL)


_CLI_CACHE: dict[tuple[str, ...], dict[str, Any]] = {}


def cli_json(*args: str) -> dict[str, Any]:
    """The JSON summary printed by ``python -m <args> --json -`` (run once per args)."""
    if args not in _CLI_CACHE:
        r = run_cli(*args, "--json", "-")
        assert r.returncode == 0, f"{args}: exit {r.returncode}: {r.stderr}"
        _CLI_CACHE[args] = json.loads(r.stdout)
    return _CLI_CACHE[args]


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, f"expected a one-line error, got:\n{r.stderr}"
    assert "Traceback" not in r.stderr, r.stderr
    return lines[0]


# ============================================================================ 1. acceptance
# Settling: within one control period, as the issue states.  Attitude RMS: 0.2 deg for
# paper-stabilization as stated; for paper-disturbance 0.25 deg, measured: flown in the
# air with the pulses on time the two runs differ by 4e-6 deg RMS (float32 on the wire),
# and every pulse one period late gives 0.45 deg, so the bound still tells on-time pulses
# from late ones.
SETTLE_TOL_S = PERIOD_S
RMS_TOL_DEG = {"paper-stabilization": 0.2, "paper-disturbance": 0.25}
ACCEPTANCE = ("paper-stabilization", "paper-disturbance")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", ACCEPTANCE)
def test_gcs_fly_settles_as_sitl_simulate(name: str) -> None:
    flown = cli_json("gcs", "fly", name, "--lockstep", "--seed", str(SEED))
    ref = cli_json("sitl", "simulate", name, "--seed", str(SEED))
    assert flown["transport"] == "mavlink" and flown["lockstep"] is True
    keys = ("settle_time_s", "settle_time_euler_s")
    note(f"{name}.settle_cli", {k: {"gcs_fly": flown[k], "sitl_simulate": ref[k]}
                                for k in keys})
    for key in keys:
        assert ref[key] is not None, f"sitl simulate never settles ({key})"
        assert flown[key] is not None, f"gcs fly never settles ({key})"
        assert abs(flown[key] - ref[key]) <= SETTLE_TOL_S + 1e-9, (
            f"{key}: gcs fly {flown[key]} s vs sitl simulate {ref[key]} s")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", ACCEPTANCE)
async def test_flown_attitude_follows_simulate_sample_for_sample(name: str) -> None:
    scenario = SCENARIOS[name]
    flown, texts = await fly_in_process(scenario)
    ref = simulate(scenario, BoundedLaw(GAINS), VEHICLE, seed=SEED, noise=True)
    common, i_fly, i_ref = aligned(flown, ref)
    steps = round(scenario.duration_s * RATE_HZ)
    err = angle_between_deg(flown.q[i_fly], ref.q[i_ref])
    rms = float(np.sqrt(np.mean(err**2)))
    s_fly, s_ref = summarize(flown), summarize(ref)
    note(f"{name}.in_process", {
        "samples": (len(flown.t_s), len(ref.t_s), len(common)),
        "attitude_rms_deg": rms, "attitude_max_deg": float(err.max()),
        "settle_time_s": (s_fly["settle_time_s"], s_ref["settle_time_s"]),
        "settle_time_euler_s": (s_fly["settle_time_euler_s"], s_ref["settle_time_euler_s"]),
        "ground": [t for t in texts if "ground" in t]})
    # The whole run is compared.
    assert common[0] == 0 and common[-1] >= steps - 1, (common[0], common[-1], steps)
    assert len(common) >= steps, f"only {len(common)} of {steps + 1} samples in common"
    ground = [t for t in texts if "ground contact" in t]
    assert not ground, (f"the served vehicle hit the ground ({ground[0]}); sitl simulate "
                        f"has no ground: its vehicle ends {ref.position_m[-1, 2]:.1f} m below "
                        f"that ground plane")
    assert rms <= RMS_TOL_DEG[name], f"attitude RMS difference {rms:.4f} deg"


@pytest.mark.timeout(60)
async def test_flown_rows_pair_each_sample_with_its_own_law_output() -> None:
    """Row k of the flight: the AHRS sample and the law output of period k, as simulate."""
    scenario = SCENARIOS["paper-stabilization"]
    flown, _ = await fly_in_process(scenario)
    ref = simulate(scenario, BoundedLaw(GAINS), VEHICLE, seed=SEED, noise=True)
    common, i_fly, i_ref = aligned(flown, ref)
    gap = {}
    for shift in (0, 1):  # 1: the flown row holds the next period's values
        j = i_ref[: len(i_ref) - 1] + shift
        i = i_fly[: len(i_fly) - 1]
        gap[shift] = (float(np.abs(flown.gamma_nm[i] - ref.gamma_nm[j]).max()),
                      float(np.abs(flown.q_meas[i] - ref.q_meas[j]).max()))
    note("paper-stabilization.row_pairing_max_gap(gamma_nm, q_meas)", gap)
    assert gap[0][0] < 1e-6 and gap[0][1] < 1e-6, (
        f"law output / AHRS sample of row k differ from simulate's period k by {gap[0]}; "
        f"against period k+1 by {gap[1]}")


PUSH_AT_RELEASE = """\
name = "push-at-release"
duration_s = 1.0
[initial]
euler_deg = [-28.0, 13.0, -23.0]
[[disturbance]]
at_s = 0.0
duration_s = 0.2
torque_nm = [0.05, 0.0, 0.0]
frame = "body"
[[disturbance]]
at_s = 0.1052636
duration_s = 0.1
torque_nm = [0.0, 0.0, 0.03]
frame = "world"
"""
"""A push from the release period on (BA_DISTURBANCE time_base RELEASE, sent before arming),
and one off the grid, 0.44 us after the start of period 8 (0.1052632 s), within the half
microsecond: in process it acts from period 8, whose time in whole microseconds (105263) is
0.6 us before it (review R1: gcs fly's recorded column said period 9)."""


@pytest.mark.timeout(60)
async def test_a_push_at_the_release_acts_in_the_release_period(tmp_path: Path) -> None:
    """Flown, the first periods' true rates are simulate's; one period late they are not.

    Sent on the release's text, as gcs fly did, a push at 0 s reached the simulator after
    the release period was integrated and acted from period 1 for what was left.
    """
    file = tmp_path / "push.toml"
    file.write_text(PUSH_AT_RELEASE, encoding="utf-8")
    scenario = load_scenario_file(file).scenario
    flown, texts = await fly_in_process(scenario)
    ref = simulate(scenario, BoundedLaw(GAINS), VEHICLE, seed=SEED, noise=True)
    push, other = scenario.disturbances
    late = simulate(dataclasses.replace(scenario, disturbances=(dataclasses.replace(
        push, start_s=PERIOD_S, duration_s=push.duration_s - PERIOD_S), other)),
        BoundedLaw(GAINS), VEHICLE, seed=SEED, noise=True)
    common, i_fly, i_ref = aligned(flown, ref)
    first = common < 24  # the pushes and a few periods after them
    assert common[0] == 0 and np.count_nonzero(first) == 24, common[:24]
    rates = flown.omega_rad_s[i_fly[first]]
    on_time = float(np.abs(rates - ref.omega_rad_s[i_ref[first]]).max())
    one_late = float(np.abs(rates - late.omega_rad_s[i_ref[first]]).max())
    note("push_at_release.max_rate_gap_rad_s", {"on_time": on_time, "one_period_late": one_late})
    assert any(t.startswith("sim: disturbance at release + 0.000 s for 0.200 s") for t in texts)
    assert on_time < 1e-5, f"first periods' rates {on_time:.3g} rad/s from simulate's"
    assert one_late > 100 * 1e-5  # the tolerance tells a one-period shift
    # the recorded disturbance column is what was flown, period for period (body axes)
    assert flown.disturbance_nm[i_fly[first]] == pytest.approx(
        ref.disturbance_nm[i_ref[first]], abs=1e-6)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("rounding", ["down", "up"])
async def test_disturbance_acts_from_the_commanded_sample(rounding: str) -> None:
    """A BA_DISTURBANCE starting at sample k's time_usec acts over periods k..k+18."""
    torque, duration_s = 0.05, 0.25
    periods = round(duration_s * RATE_HZ)
    async with running_stack(lockstep=True) as (_, client):
        texts = TextLog(client)
        rates: dict[int, float] = {}
        client.subscribe("HIL_STATE_QUATERNION", lambda m: rates.__setitem__(
            sample_index(int(m.time_usec)), float(m.rollspeed)))
        await set_interval(client, _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, EVERY_LOOP_US)
        await arm(client)
        await texts.wait("released at", 5.0)
        while not rates:
            await asyncio.sleep(0.01)
        # A start 10 s (simulated) ahead whose time in us was rounded down / up.
        k = max(rates) + 760
        while (round(k * PERIOD_US) > k * PERIOD_US) != (rounding == "up"):
            k += 1
        client.disturbance((torque, 0.0, 0.0), duration_s=duration_s,
                           start_time_usec=round(k * PERIOD_US))
        await texts.wait("sim: disturbance at", 2.0)
        while max(rates) < k + periods + 10:
            await asyncio.sleep(0.05)
    window = sorted(j for j in rates if k - 20 <= j <= k + periods + 10)
    assert_consecutive(window, "HIL_STATE_QUATERNION around the pulse")
    # 0.05 N m on roll adds about 0.08 rad/s per period; hovering, the rate moves by 1e-3.
    pushed = [j for j in range(k - 20, k + periods + 10)
              if rates[j + 1] - rates[j] > 0.02]
    note(f"disturbance.start_rounded_{rounding}", {
        "commanded_k": k, "first_k": pushed[0] if pushed else None, "periods": len(pushed)})
    assert pushed, "the disturbance never acted"
    assert pushed[0] == k, f"commanded at sample {k}, acted from sample {pushed[0]}"
    assert pushed == list(range(k, k + periods)), f"acted over {pushed[0]}..{pushed[-1]}"


# ============================================================================ 2. lockstep
@pytest.mark.timeout(60)
async def test_lockstep_stall_and_resume_through_the_autopilot() -> None:
    async with running_stack(lockstep=True) as (stack, client):
        seen: list[tuple[float, int]] = []
        client.subscribe("HIL_STATE_QUATERNION",
                         lambda m: seen.append((time.monotonic(), int(m.time_usec))))
        await set_interval(client, _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, EVERY_LOOP_US)
        await arm(client)
        await asyncio.sleep(0.5)
        assert stack.autopilot is not None
        pid = stack.autopilot.process.pid
        os.kill(pid, signal.SIGSTOP)
        try:
            await asyncio.sleep(0.5)
        finally:
            os.kill(pid, signal.SIGCONT)
        resumed = time.monotonic()
        await asyncio.sleep(0.5)
        # By sample index, not arrival time (a busy machine may deliver late what was
        # already on its way): the last sample before the resume, the first after it.
        last_before = max((k for t, k in seen if t < resumed), default=None)
        after = [k for t, k in seen if t >= resumed]
        assert last_before is not None and after, "no samples around the stall"
        k_last, k_next = sample_index(last_before), sample_index(after[0])
        note("lockstep.stall", {"k_last_before": k_last, "k_first_after": k_next,
                                "samples_total": len(seen),
                                "rate_steps_per_wall_s": round(len(after) / 0.5)})
        # Simulated time did not advance during the 0.5 s stop (38 periods in real time).
        assert k_next == k_last + 1, f"stall: k {k_last} then {k_next}"
        assert_consecutive([sample_index(k) for _, k in seen], "HIL_STATE_QUATERNION")


@pytest.mark.timeout(60)
async def test_lockstep_new_autopilot_resumes_from_the_stalled_step(tmp_path: Path) -> None:
    async with running_stack(lockstep=True) as (stack, client):
        seen: list[int] = []
        client.subscribe("HIL_STATE_QUATERNION", lambda m: seen.append(int(m.time_usec)))
        await set_interval(client, _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, EVERY_LOOP_US)
        await arm(client)
        await asyncio.sleep(0.5)
        old = stack.autopilot
        assert old is not None
        old.process.kill()
        await old.process.wait()
        await old.stop()  # reaped: only its output readers are left to cancel
        await asyncio.sleep(0.2)
        assert_consecutive([sample_index(t) for t in seen], "first autopilot")
        k_last = sample_index(seen[-1])

        # Where the simulator stands: on a new connection it sends its current sample.
        reader, writer = await asyncio.open_connection("127.0.0.1", stack.sim_port)
        codec = _M.MAVLink(None, srcSystem=255, srcComponent=190)
        k_sim = None
        try:
            while k_sim is None:
                data = await asyncio.wait_for(reader.read(65536), 5.0)
                assert data, "simulator closed the probe connection"
                for msg in codec.parse_buffer(data) or ():
                    if msg.get_type() == "HIL_STATE_QUATERNION" and k_sim is None:
                        k_sim = sample_index(int(msg.time_usec))
        finally:
            writer.close()
        # The last sample the GCS saw was answered (k_last + 1) or was being answered when
        # the process died after its actuator write but before its UDP flush (k_last + 2).
        assert k_sim in (k_last + 1, k_last + 2), f"simulator at k={k_sim}, GCS saw {k_last}"
        assert k_sim > 100  # not restarted

        log_dir = tmp_path / "second"
        log_dir.mkdir()
        new = await spawn("autopilot", [
            "-m", "autopilot", "--lockstep", "--sim", f"tcp:127.0.0.1:{stack.sim_port}",
            "--gcs-port", str(client.local[1]), "--gcs-local-port", "0",
            "--api-port", str(free_udp_port()), "--api-local-port", "0",
            "--log-dir", str(log_dir)])
        stack.autopilot = new  # stopped with the stack, whatever happens
        line = await new.first_line(r"gcs udp ([\d.]+):(\d+)")
        new.start_draining()
        client.link.remote = (line.group(1), int(line.group(2)))
        n_old = len(seen)
        await set_interval(client, _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, EVERY_LOOP_US)
        await asyncio.sleep(0.5)
        later = [sample_index(t) for t in seen[n_old:]]
        assert later and later[0] >= k_sim, (
            f"no telemetry from the new autopilot after k={k_sim}: {later[:3]}; "
            f"{new.error_text()}")
        assert_consecutive(later, "second autopilot")
        await new.stop()
        logs = sorted(log_dir.glob("*.tlog"))
        assert len(logs) == 1, logs
        received = [sample_index(int(r.msg.time_usec)) for r in read_tlog(
            logs[0], types={"HIL_STATE_QUATERNION"}) if r.msg.get_srcComponent() == SIM_COMP]
        sent = [sample_index(int(r.msg.time_usec)) for r in read_tlog(
            logs[0], types={"HIL_ACTUATOR_CONTROLS"})]
        note("lockstep.reconnect", {"k_gcs_last": k_last, "k_sim": k_sim,
                                    "k_first_new": received[0] if received else None,
                                    "steps_new": len(received)})
        assert received[0] == k_sim, f"new autopilot started at k={received[0]}, sim at {k_sim}"
        assert_consecutive(received, "samples received by the new autopilot")
        assert sent[0] == k_sim
        assert_consecutive(sent, "HIL_ACTUATOR_CONTROLS of the new autopilot")


# ============================================================================ 3. setpoints
QA = euler_q(10.0, -5.0, 20.0)
QB = euler_q(-15.0, 8.0, -30.0)
QC = euler_q(25.0, 0.0, 0.0)
QD = euler_q(0.0, -12.0, 45.0)


class TargetLog:
    """ATTITUDE_TARGET telemetry, every loop."""

    def __init__(self, client: GcsClient) -> None:
        self.rows: list[tuple[np.ndarray, float]] = []
        client.subscribe("ATTITUDE_TARGET", self._take)

    def _take(self, msg: Any) -> None:
        self.rows.append((np.asarray(msg.q, dtype=float), float(msg.thrust)))

    async def until(self, q: Sequence[float], thrust: float, timeout_s: float = 3.0) -> int:
        """Index of the first row (from now) showing ``q`` and ``thrust`` (float32)."""
        start = len(self.rows)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for i in range(start, len(self.rows)):
                if self.matches(i, q, thrust):
                    return i
            await asyncio.sleep(0.02)
        last = self.rows[-1] if self.rows else None
        raise AssertionError(f"ATTITUDE_TARGET never showed q={q}, thrust={thrust}; "
                             f"last {last}")

    def matches(self, i: int, q: Sequence[float], thrust: float) -> bool:
        rq, rt = self.rows[i]
        return bool(np.allclose(rq, f32(q), atol=2e-7)) and abs(rt - thrust) < 1e-6

    async def hold(self, q: Sequence[float], thrust: float, start: int, seconds: float) -> None:
        """Every row from ``start`` for ``seconds`` shows ``q`` and ``thrust``."""
        await asyncio.sleep(seconds)
        rows = range(start, len(self.rows))
        assert len(rows) >= int(0.5 * seconds * RATE_HZ), f"only {len(rows)} ATTITUDE_TARGET"
        bad = [i for i in rows if not self.matches(i, q, thrust)]
        assert not bad, f"reference changed: {self.rows[bad[0]]}, expected q={q} t={thrust}"


def send_target(client: GcsClient, q: Sequence[float], thrust: float, mask: int = 7) -> None:
    client.send(_M.MAVLink_set_attitude_target_message(
        0, client.target_system, client.target_component, mask, [float(c) for c in q],
        0.0, 0.0, 0.0, thrust))


@pytest.mark.timeout(60)
async def test_set_attitude_target_rejects_normalises_and_honours_type_mask() -> None:
    async with running_stack(lockstep=False) as (_, client):
        texts = TextLog(client)
        targets = TargetLog(client)
        # One setpoint keeps OFFBOARD for a minute: the checks below are not re-fed.
        await set_param(client, "COM_OF_LOSS_T", 60.0)
        await set_interval(client, _M.MAVLINK_MSG_ID_ATTITUDE_TARGET, EVERY_LOOP_US)
        send_target(client, QA, 0.5)
        await asyncio.sleep(0.05)
        offboard = (_M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        result = await client.command_long(_M.MAV_CMD_DO_SET_MODE, offboard)
        assert result == _M.MAV_RESULT_ACCEPTED, f"OFFBOARD: result {result}"
        await targets.until(QA, 0.5)

        for bad in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 0.0),
                    (1.0, math.inf, 0.0, 0.0)):
            n_texts, n_rows = len(texts.texts), len(targets.rows)
            send_target(client, bad, 0.9)
            text = await texts.wait("attitude target rejected", 2.0, start=n_texts)
            assert text.endswith("zero, NaN or infinite quaternion"), text
            await targets.hold(QA, 0.5, n_rows, 0.25)

        # A valid quaternion of norm 2 is normalised.
        send_target(client, [2.0 * c for c in QB], 0.5)
        i = await targets.until(QB, 0.5)
        assert abs(np.linalg.norm(targets.rows[i][0]) - 1.0) < 1e-6
        send_target(client, (2.0, 0.0, 0.0, 0.0), 0.5)
        i = await targets.until(quat.IDENTITY, 0.5)
        assert targets.rows[i][0].tolist() == [1.0, 0.0, 0.0, 0.0]

        # ATTITUDE_IGNORE (128): the thrust changes, the attitude stays.
        send_target(client, QC, 0.3, mask=7 | 128)
        i = await targets.until(quat.IDENTITY, 0.3)
        await targets.hold(quat.IDENTITY, 0.3, i, 0.2)
        # THROTTLE_IGNORE (64): the attitude changes, and the height hold (autopilot.modes)
        # makes the thrust, not the setpoint: disarmed and held level by the simulator,
        # MPC_THR_HOVER tilt-compensated by the AHRS sample's (noise-sized) tilt.
        vehicle = load_vehicle()
        hover = vehicle.hover_thrust_n / vehicle.geometry.max_thrust_n
        send_target(client, QD, 0.9, mask=7 | 64)
        deadline = time.monotonic() + 3.0
        while not [r for r in targets.rows[-5:] if np.allclose(r[0], f32(QD), atol=2e-7)]:
            assert time.monotonic() < deadline, f"ATTITUDE_TARGET never showed {QD}"
            await asyncio.sleep(0.02)
        await asyncio.sleep(0.2)
        rq, rt = targets.rows[-1]
        assert np.allclose(rq, f32(QD), atol=2e-7) and abs(rt - hover) < 1e-3, (rq, rt)
        assert not [t for t in texts.texts if "rejected" in t][3:], texts.texts


# ============================================================================ 4. watchdog
@pytest.mark.timeout(60)
async def test_watchdog_in_real_time_when_the_simulator_stalls() -> None:
    async with running_stack(lockstep=False) as (stack, client):
        texts = TextLog(client)
        await arm(client)
        await asyncio.sleep(0.3)
        hb = await request_message(client, _M.MAVLINK_MSG_ID_HEARTBEAT, "HEARTBEAT")
        assert hb.system_status == _M.MAV_STATE_ACTIVE
        assert stack.sim is not None
        pid = stack.sim.process.pid
        n = len(texts.texts)
        os.kill(pid, signal.SIGSTOP)
        try:
            # The stall lasts until the checks are done (at least 0.3 s), however slowly a
            # busy machine runs them; the detection time is measured by
            # ``bench/bench_loop.py --watchdog N`` (about 0.04 s: 3 periods and a check).
            t0 = time.monotonic()
            text = await texts.wait("AHRS: no sample", 10.0, start=n)
            detected = time.monotonic() - t0
            hb = await request_message(client, _M.MAVLINK_MSG_ID_HEARTBEAT, "HEARTBEAT")
            await asyncio.sleep(max(0.0, 0.3 - (time.monotonic() - t0)))
        finally:
            os.kill(pid, signal.SIGCONT)
        note("watchdog.detection_s", round(detected, 3))
        assert "motors stopped" in text, text
        assert hb.system_status == _M.MAV_STATE_CRITICAL, hb
        n = len(texts.texts)
        await texts.wait("samples resumed", 2.0, start=n - 0)
        await asyncio.sleep(0.1)
        hb = await request_message(client, _M.MAVLINK_MSG_ID_HEARTBEAT, "HEARTBEAT")
        assert hb.system_status == _M.MAV_STATE_ACTIVE, hb


@pytest.mark.timeout(60)
async def test_watchdog_disarmed_warns_without_an_alarm() -> None:
    """Disarmed, nothing is stopped: a WARNING, not "motors stopped" (CRITICAL) on a busy host."""
    async with running_stack(lockstep=False) as (stack, client):
        severities: list[tuple[int, str]] = []  # one chunk each: under 50 characters
        client.subscribe("STATUSTEXT",
                         lambda m: severities.append((m.severity, text_of(m.text))))
        texts = TextLog(client)
        await asyncio.sleep(0.3)
        assert stack.sim is not None
        pid = stack.sim.process.pid
        n = len(texts.texts)
        os.kill(pid, signal.SIGSTOP)
        try:
            text = await texts.wait("AHRS: no sample", 10.0, start=n)
            await asyncio.sleep(0.1)
        finally:
            os.kill(pid, signal.SIGCONT)
        assert text == "AHRS: no sample for 3 periods (disarmed)", text
        assert (_M.MAV_SEVERITY_WARNING, text) in severities
        await texts.wait("samples resumed", 5.0, start=n)


# ============================================================================ 5. timing
@pytest.mark.timeout(60)
@pytest.mark.parametrize("lockstep", [False, True], ids=["realtime", "lockstep"])
async def test_loop_timing_statistics(lockstep: bool) -> None:
    """The loop statistics of BA_CONTROLLER_STATUS: exact in lockstep, consistent in real time.

    Real-time figures (mean period, late loops, loop rate) depend on the machine's load:
    they are measured by ``bench/bench_loop.py --realtime S``, not asserted here.
    """
    async with running_stack(lockstep=lockstep) as (_, client):
        rows: list[Any] = []
        client.subscribe("BA_CONTROLLER_STATUS", rows.append)
        await asyncio.sleep(3.0 if not lockstep else 1.0)
        deadline = time.monotonic() + 30.0  # a busy machine sends fewer rows per second
        while len(rows) < 10 and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        assert len(rows) >= 10, f"only {len(rows)} BA_CONTROLLER_STATUS"
        counts = [r.loop_count for r in rows]
        assert all(b > a for a, b in zip(counts, counts[1:], strict=False)), \
            "loop_count not increasing"
        last = rows[-1]
        note(f"timing.{'lockstep' if lockstep else 'realtime'}", {
            "period_mean_s": last.period_mean_s, "period_min_s": last.period_min_s,
            "period_max_s": last.period_max_s, "period_rms_s": last.period_rms_s,
            "late_count": last.late_count, "loop_count": last.loop_count})
        if lockstep:
            for r in rows[1:]:
                assert abs(r.period_mean_s - PERIOD_S) <= 1e-5, r.period_mean_s
                assert abs(r.period_min_s - PERIOD_S) <= 1e-5, r.period_min_s
                assert abs(r.period_max_s - PERIOD_S) <= 1e-5, r.period_max_s
                assert r.late_count == 0
        else:
            # What holds however busy the machine is: the figures describe the loops counted.
            lates = [r.late_count for r in rows]
            assert all(b >= a for a, b in zip(lates, lates[1:], strict=False)), lates
            for r in rows[1:]:
                assert r.loop_count >= 1 and 0 <= r.late_count <= r.loop_count, r
                # (float32 fields: a relative 1e-6 and an absolute 2e-9 s cover their rounding)
                assert 0.0 <= r.period_min_s <= r.period_mean_s * (1 + 1e-6), r
                assert r.period_mean_s <= r.period_max_s * (1 + 1e-6), r
                # RMS of (period - nominal) is at least |mean period - nominal|.
                assert r.period_rms_s >= abs(r.period_mean_s - PERIOD_S) * (1 - 1e-6) - 2e-9, r
                # a loop is late when its period exceeds 1.2 nominal periods
                if r.late_count:
                    assert r.period_max_s > 1.2 * PERIOD_S * (1 - 1e-6), r
                else:
                    assert r.period_max_s <= 1.2 * PERIOD_S * (1 + 1e-6), r
                # the periods counted fit in the autopilot's time since its clock started
                assert r.period_mean_s * r.loop_count <= r.time_usec * 1e-6 * (1 + 1e-5), r


# ============================================================================ 6. gcs fly CLI
@pytest.mark.timeout(60)
def test_gcs_fly_json_has_the_keys_of_sitl_simulate() -> None:
    flown = cli_json("gcs", "fly", "paper-stabilization", "--lockstep", "--seed", str(SEED))
    ref = cli_json("sitl", "simulate", "paper-stabilization", "--seed", str(SEED))
    missing = sorted(set(ref) - set(flown))
    note("gcs_fly.json", {"missing_keys": missing, "samples": (flown["samples"], ref["samples"]),
                          "sim_time_s": (flown["sim_time_s"], ref["sim_time_s"])})
    problems = []
    if missing:
        problems.append(f"keys of sitl simulate missing: {missing}")
    if flown["samples"] != ref["samples"]:
        problems.append(f"samples {flown['samples']} vs {ref['samples']}")
    if abs(flown["sim_time_s"] - ref["sim_time_s"]) > 1e-6:
        problems.append(f"sim_time_s {flown['sim_time_s']} vs {ref['sim_time_s']}")
    assert not problems, "; ".join(problems)


@pytest.mark.timeout(60)
def test_gcs_fly_plot_and_realtime(tmp_path: Path) -> None:
    png = tmp_path / "fly.png"
    r = run_cli("gcs", "fly", "paper-stabilization", "--duration", "1", "--plot", str(png),
                "--json", str(tmp_path / "fly.json"))
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000

    r = run_cli("gcs", "fly", "paper-stabilization", "--realtime", "--duration", "2",
                "--json", "-")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    note("gcs_fly.realtime", {k: summary[k] for k in ("sim_time_s", "wall_time_s",
                                                     "real_time_factor", "samples")})
    assert summary["lockstep"] is False and summary["transport"] == "mavlink"
    assert summary["sim_time_s"] == pytest.approx(2.0, abs=2.5 * PERIOD_S)
    # Real time never runs ahead of the wall clock; how far it falls behind depends on the
    # machine's load (``bench/bench_loop.py --realtime S`` prints the real-time factor).
    assert 0.0 < summary["real_time_factor"] <= 1.1, summary["real_time_factor"]


@pytest.mark.timeout(60)
def test_gcs_fly_start_failures_are_one_line() -> None:
    r = run_cli("gcs", "fly", "paper-stabilization", "--vehicle", "/nonexistent")
    assert r.returncode == 2, r.stderr
    assert "/nonexistent" in one_line_error(r)
    # /dev/stdin (a pipe here) is not a regular file: refused before any child starts, as
    # the children would read another file there (they run with stdin=DEVNULL).
    r = run_cli("gcs", "fly", "paper-stabilization", "--vehicle", "/dev/stdin",
                stdin_text=DEFAULT_VEHICLE_FILE.read_text())
    assert r.returncode == 2, (r.returncode, r.stderr)
    line = one_line_error(r)
    assert "/dev/stdin" in line and "regular file" in line, line


@pytest.mark.timeout(60)
def test_gcs_fly_sigint_stops_its_children() -> None:
    seed = str(1_000_000 + os.getpid())  # a unique argument of the simulator's command line
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "fly", "paper-disturbance",
                             "--realtime", "--seed", seed, "--json", "-"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 30.0
        sims: list[int] = []
        pilots: list[int] = []
        while time.monotonic() < deadline and not (sims and pilots):
            time.sleep(0.1)
            kids = children_of(proc.pid)
            sims = [p for p in kids if "sitl" in proc_cmdline(p)]
            pilots = [p for p in kids if "autopilot" in proc_cmdline(p)]
            assert proc.poll() is None, proc.communicate()
        assert sims and pilots, "gcs fly did not start its children"
        assert [p for p in pids_with_args("--seed", seed) if p != proc.pid] == sims
        sim_arg = proc_cmdline(pilots[0])[proc_cmdline(pilots[0]).index("--sim") + 1]
        time.sleep(2.0)  # flying
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            for pid in descendants_of(proc.pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            proc.kill()
            proc.wait()
    note("gcs_fly.sigint", {"exit": proc.returncode, "stderr": err.strip()[-200:]})
    assert proc.returncode == 130, (proc.returncode, err)
    assert "interrupted" in err and "Traceback" not in err, err
    assert pids_with_args("--seed", seed) == [], "simulator left running"
    assert pids_with_args("--sim", sim_arg) == [], "autopilot left running"
    for pid in (*sims, *pilots):
        assert not Path(f"/proc/{pid}").exists() or not proc_cmdline(pid), pid


# ============================================================================ 7. tlog
@pytest.mark.timeout(60)
@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
async def test_actuator_controls_carry_the_lockstep_flag(tmp_path: Path, lockstep: bool) -> None:
    async with running_stack(lockstep=lockstep, log_dir=tmp_path) as (_, client):
        await arm(client)
        await asyncio.sleep(1.0)
    logs = sorted(tmp_path.glob("*.tlog"))
    assert len(logs) == 1, logs
    records = list(read_tlog(logs[0], types={"HIL_ACTUATOR_CONTROLS", "HIL_STATE_QUATERNION"}))
    controls = [r.msg for r in records if r.msg.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len(controls) >= 50, len(controls)
    flags = {m.flags for m in controls}
    note(f"tlog.{'lockstep' if lockstep else 'realtime'}", {
        "actuator_frames": len(controls), "flags": sorted(flags)})
    if lockstep:
        assert all(m.flags & _M.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP for m in controls), flags
        ks = [sample_index(int(m.time_usec)) for m in controls]
        assert_consecutive(ks, "HIL_ACTUATOR_CONTROLS in lockstep")
        states = [sample_index(int(r.msg.time_usec)) for r in records
                  if r.msg.get_type() == "HIL_STATE_QUATERNION"
                  and r.msg.get_srcComponent() == SIM_COMP]
        assert states[:len(ks)] == ks  # each command answers the sample just received
    else:
        assert not any(m.flags & _M.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP for m in controls)
    armed = [m for m in controls if m.mode & _M.MAV_MODE_FLAG_SAFETY_ARMED]
    assert armed and any(max(m.controls[:4]) > 0.0 for m in armed)

