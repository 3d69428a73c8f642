"""``gcs fly`` as issue 15 starts it: the children spawned before the ground station's own
imports, its port held until its link binds it, the children stopped while the summary is
worked out; ``--shm`` flies the same flight over shared memory.  The summary is the one of
the stack started the old way (paper-stabilization: settle_time_euler_s 1.539474, the
figure of every earlier stop), and the tlog replays."""

from __future__ import annotations

import json
from pathlib import Path

from support import one_line_error, run_module

CLOCK_FIELDS = ("wall_time_s", "real_time_factor")


def _summary(text: str) -> dict:
    summary = json.loads(text)
    for key in CLOCK_FIELDS:
        summary.pop(key)
    return summary


def test_fly_over_tcp_and_shm_gives_the_paper_flight(tmp_path: Path) -> None:
    tlog = tmp_path / "flight.tlog"
    tcp = run_module("gcs", "fly", "paper-stabilization", "--tlog", str(tlog), timeout_s=120.0,
                     cwd=tmp_path)
    assert tcp.returncode == 0, tcp.stderr
    shm = run_module("gcs", "fly", "paper-stabilization", "--shm", timeout_s=120.0,
                     cwd=tmp_path)
    assert shm.returncode == 0, shm.stderr
    summary = _summary(tcp.stdout)
    assert summary["settle_time_euler_s"] == 1.539474 and summary["passed"] is True
    assert summary["lockstep"] is True and summary["samples"] == 381
    assert _summary(shm.stdout) == summary
    replay = run_module("gcs", "check-replay", str(tlog), timeout_s=120.0)
    assert replay.returncode == 0 and "PASS" in replay.stdout, replay.stdout + replay.stderr


def test_shm_with_connect_is_refused_in_one_line() -> None:
    r = run_module("gcs", "fly", "paper-stabilization", "--shm", "--connect",
                   "udp:127.0.0.1:14550")
    assert r.returncode == 2
    assert one_line_error(r) == ("gcs fly: error: --shm is for the stack gcs fly starts: "
                                 "with --connect it flies a running one")
