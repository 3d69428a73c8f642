"""A failed params save is reported once and retried (issue 10, defect 5), on real files."""

from __future__ import annotations

import json
from pathlib import Path

from autopilot.params import ParamStore
from autopilot.params_file import Saver
from mavlink_dialect import mavlink as M


def test_a_failed_save_is_reported_once_and_retried(tmp_path: Path) -> None:
    target = tmp_path / "params.json"
    target.mkdir()  # os.replace onto a directory fails, as on a read-only location
    store = ParamStore.for_vehicle(hover_thrust=0.5)
    reports: list[tuple[int, str]] = []
    saver = Saver(target, store.save, lambda severity, text: reports.append((severity, text)))
    assert store.set("ATT_KAPPA", 0.06).accepted
    assert saver.save() is False
    assert saver.pending
    assert len(reports) == 1
    severity, text = reports[0]
    assert severity == M.MAV_SEVERITY_WARNING
    assert text.startswith("params: save failed (") and text.endswith("): will retry")
    assert saver.save() is False and saver.retry() is False
    assert len(reports) == 1, "one report per failure episode"
    target.rmdir()  # the location becomes writable
    assert saver.retry() is True
    assert not saver.pending
    assert json.loads(target.read_text()) == {"ATT_KAPPA": 0.06}
    assert reports[1] == (M.MAV_SEVERITY_INFO, "params: saved after 3 failed attempts")
    assert saver.retry() is True and len(reports) == 2  # nothing owed: nothing written
    target.unlink()
    target.mkdir()
    assert saver.save() is False and len(reports) == 3, "a new episode is reported again"


def test_a_parent_that_is_a_file_is_reported(tmp_path: Path) -> None:
    parent = tmp_path / "not_a_dir"
    parent.write_text("x")
    reports: list[str] = []
    store = ParamStore.for_vehicle(hover_thrust=0.5)
    saver = Saver(parent / "params.json", store.save, lambda s, text: reports.append(text))
    assert saver.save() is False
    assert len(reports) == 1 and "save failed" in reports[0]
    assert list(tmp_path.iterdir()) == [parent]


def test_no_params_file_means_nothing_to_do() -> None:
    saver = Saver(None, lambda path: None, lambda s, t: None)
    assert saver.save() is True and saver.retry() is True and not saver.pending
