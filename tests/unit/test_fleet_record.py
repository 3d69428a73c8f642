"""``gcs record --zenoh``: each vehicle is asked for its parameters until it answers."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs import fleet_record
from gcs.fleet_record import PARAM_REQUESTS, PARAM_RETRY_S, FleetRecorder


def test_parameters_are_asked_again_until_a_param_value_comes(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(fleet_record.time, "monotonic", lambda: now[0])
    asked: list[int] = []
    rec = FleetRecorder(tmp_path, "fleet", request_params=asked.append)
    try:
        rec.on_sample("fleet/3/1/HEARTBEAT", b"")
        assert asked == [3]  # at once when first heard
        rec.on_sample("fleet/3/1/ATTITUDE_QUATERNION", b"")
        assert asked == [3]  # not again before the retry time
        now[0] += PARAM_RETRY_S
        rec.on_sample("fleet/3/in", b"")  # a ground station's message: not the vehicle
        rec.on_sample("fleet/3/1/HEARTBEAT", b"")
        assert asked == [3, 3]  # the first request was lost: asked again
        rec.on_sample("fleet/3/1/PARAM_VALUE", b"")
        now[0] += 10 * PARAM_RETRY_S
        rec.on_sample("fleet/3/1/HEARTBEAT", b"")
        assert asked == [3, 3]  # answered: never again
        for _ in range(3 * PARAM_REQUESTS):  # a vehicle that never answers: bounded
            now[0] += PARAM_RETRY_S
            rec.on_sample("fleet/4/1/HEARTBEAT", b"")
        assert asked.count(4) == PARAM_REQUESTS
    finally:
        rec.close()
