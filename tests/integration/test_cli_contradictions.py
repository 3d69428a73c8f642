"""Options that contradict each other are refused in one line, exit code 2 (issue 12)."""

from __future__ import annotations

import pytest

from tests.support import one_line_error, run_module


@pytest.mark.timeout(60)
def test_sitl_serve_refuses_speed_in_lockstep() -> None:
    r = run_module("sitl", "serve", "--lockstep", "--speed", "2", "--port", "0", timeout_s=30)
    assert r.returncode == 2
    assert one_line_error(r) == ("sitl serve: error: --speed is for real time: in --lockstep "
                                 "the simulator runs as fast as the autopilot answers")


@pytest.mark.timeout(60)
def test_gcs_fly_refuses_speed_without_realtime() -> None:
    r = run_module("gcs", "fly", "paper-stabilization", "--speed", "2", timeout_s=30)
    assert r.returncode == 2 and r.stdout == ""
    assert "--speed needs --realtime" in one_line_error(r)
