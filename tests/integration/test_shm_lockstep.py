"""Shared-memory lockstep (``sitl serve --shm NAME``, ``autopilot --sim shm:NAME``) as real
processes: the same flight as over TCP to the bit, one autopilot at a time, a killed
autopilot or simulator seen at once (the simulator's segment taken over by the next one),
and one-line errors for bad input."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from support import free_udp_port, one_line_error, run_module, stop_process

from airframe.vehicle import load_vehicle
from autopilot.law import Gains
from gcs.client import GcsClient
from gcs.fly import LOCKSTEP_OFFBOARD_TIMEOUT_S, fly, simulator_args
from mavlink_dialect.shm_segment import segment_path
from sitl.metrics import summarize
from sitl.scenarios import SCENARIOS
from sitl.simulation import Trajectory
from sitl.stack import Stack, unique_shm_name


async def _flight(transport: str) -> Trajectory:
    scenario = SCENARIOS["paper-stabilization"]
    client = await GcsClient(("127.0.0.1", 0)).open()
    stack = Stack(gcs_port=client.local[1], lockstep=True, transport=transport,
                  sim_args=simulator_args(scenario, seed=3))
    try:
        await stack.start()
        return await fly(client, scenario, load_vehicle(), Gains.paper(), seed=3, noise=True,
                         lockstep=True, offboard_timeout_s=LOCKSTEP_OFFBOARD_TIMEOUT_S)
    finally:
        client.close()
        await stack.stop()
        if stack.shm_name is not None:
            assert not os.path.exists(segment_path(stack.shm_name)), "segment left behind"


@pytest.mark.timeout(120)
async def test_a_flight_over_shared_memory_is_the_tcp_flight_to_the_bit() -> None:
    tcp = await _flight("tcp")
    shm = await _flight("shm")
    assert len(shm.t_s) == len(tcp.t_s) > 300
    for f in fields(Trajectory):
        a, b = getattr(tcp, f.name), getattr(shm, f.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b, equal_nan=True), \
                f"{f.name} differs between TCP and shared memory"
    wall = ("wall_time_s", "real_time_factor")  # the only keys that may differ

    def flown(t: Trajectory) -> str:
        return json.dumps({k: v for k, v in summarize(t).items() if k not in wall},
                          sort_keys=True)

    assert flown(shm) == flown(tcp)


class Proc:
    """A child whose stderr goes to a file (read while it runs); killed at the end."""

    def __init__(self, tmp: Path, tag: str, *args: str) -> None:
        self.err_path = tmp / f"{tag}.err"
        self.err = self.err_path.open("w")
        self.proc = subprocess.Popen([sys.executable, "-m", *args], stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=self.err, text=True)

    def first_line(self, timeout_s: float = 30.0) -> str:
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        return self.proc.stdout.readline() if ready else ""  # type: ignore[union-attr]

    def stderr(self) -> str:
        return self.err_path.read_text()

    def wait_err(self, text: str, count: int = 1, timeout_s: float = 20.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            err = self.stderr()
            if err.count(text) >= count:
                return err
            time.sleep(0.02)
        raise AssertionError(f"no {text!r} (x{count}) on stderr within {timeout_s} s:\n"
                             f"{self.stderr()}")


@pytest.fixture
def procs() -> Iterator[list[Proc]]:
    started: list[Proc] = []
    yield started
    for p in reversed(started):
        stop_process(p.proc)  # SIGTERM first: a simulator removes its segment
        p.proc.communicate()
        p.err.close()


def _autopilot(tmp: Path, tag: str, name: str) -> Proc:
    return Proc(tmp, tag, "autopilot", "--lockstep", "--sim", f"shm:{name}", "--no-log",
                "--gcs-port", str(free_udp_port()), "--gcs-local-port", "0",
                "--api-port", str(free_udp_port()), "--api-local-port", "0")


@pytest.mark.timeout(120)
def test_one_autopilot_at_a_time_a_killed_simulator_and_its_stale_segment(
        tmp_path: Path, procs: list[Proc]) -> None:
    name = unique_shm_name()
    path = segment_path(name)
    sim = Proc(tmp_path, "sim1", "sitl", "serve", "--lockstep", "--shm", name)
    procs.append(sim)
    assert sim.first_line() == f"sitl serve: listening on shm:{name}\n"
    first = _autopilot(tmp_path, "ap1", name)
    procs.append(first)
    first.wait_err(f"connected to the simulator at shm:{name}")
    # A second autopilot is refused, as over TCP (the simulator's STATUSTEXT, then the close).
    second = _autopilot(tmp_path, "ap2", name)
    procs.append(second)
    second.wait_err(f"simulator shm:{name} refused this autopilot")
    sim.wait_err(f"refused the connection from shm:{name} (pid {second.proc.pid})")
    stop_process(second.proc)
    # A second simulator of the same name: a one-line error.
    again = run_module("sitl", "serve", "--lockstep", "--shm", name)
    assert again.returncode == 1
    assert one_line_error(again) == f"sitl serve: error: shm:{name} is in use by another " \
                                    "simulator"
    # The first autopilot killed: the simulator sees it at once and serves the next one.
    os.kill(first.proc.pid, signal.SIGKILL)
    first.proc.wait(10)
    sim.wait_err(f"autopilot at shm:{name} (pid {first.proc.pid}) gone")
    first = _autopilot(tmp_path, "ap3", name)
    procs.append(first)
    first.wait_err(f"connected to the simulator at shm:{name}")
    # The simulator killed: its autopilot sees it at once, and keeps trying.
    os.kill(sim.proc.pid, signal.SIGKILL)
    sim.proc.wait(10)
    first.wait_err(f"lost the simulator at shm:{name}")
    assert os.path.exists(path), "SIGKILL leaves the segment behind"
    # A new simulator takes the stale segment over (said once) and the autopilot is back.
    sim2 = Proc(tmp_path, "sim2", "sitl", "serve", "--lockstep", "--shm", name)
    procs.append(sim2)
    assert sim2.first_line() == f"sitl serve: listening on shm:{name}\n"
    assert f"shm:{name}: taking over the segment left by a simulator that is gone (pid " \
           f"{sim.proc.pid})" in sim2.stderr()
    first.wait_err(f"connected to the simulator at shm:{name}", count=2)
    assert stop_process(sim2.proc) == 0
    assert not os.path.exists(path), "the simulator's exit removes its segment"
    assert stop_process(first.proc) == 0  # it did not hang on the lost simulator
    assert "Traceback" not in first.stderr() + sim2.stderr()


@pytest.mark.timeout(60)
def test_bad_names_and_foreign_files_are_one_line_errors() -> None:
    r = run_module("sitl", "serve", "--lockstep", "--shm", "a/b")
    assert r.returncode == 2 and "--shm: bad shared-memory name 'a/b'" in one_line_error(r)
    r = run_module("autopilot", "--lockstep", "--sim", "shm:")
    assert r.returncode == 2 and "--sim: bad shared-memory name ''" in one_line_error(r)
    r = run_module("sitl", "serve", "--lockstep", "--shm", "x", "--takeover")
    assert r.returncode == 2 and "--takeover is for TCP" in one_line_error(r)
    name = unique_shm_name()
    path = Path(segment_path(name))
    path.write_bytes(b"someone else's data")
    try:
        r = run_module("sitl", "serve", "--lockstep", "--shm", name)
        assert r.returncode == 1
        assert "is not a segment of sitl serve --shm" in one_line_error(r)
        assert path.read_bytes() == b"someone else's data"  # left alone
    finally:
        path.unlink()
