"""Any params file gives defaults and one clear warning, never a crash or a hang (defect 4).

Real files in ``tmp_path``: deep nesting, huge integers, NaN literals, a FIFO, a device, a
directory, an oversized file, bytes that are not UTF-8.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from support import read_fifo

from autopilot import params_file
from autopilot.params import MAX_LOAD_WARNINGS, ParamStore

DEADLINE_S = 10.0


def store() -> ParamStore:
    return ParamStore.for_vehicle(hover_thrust=0.5)


def defaults() -> list[object]:
    return [p.value for p in store()]


def load(path: Path) -> tuple[ParamStore, list[str]]:
    s = store()
    return s, s.load(path)


@pytest.mark.parametrize(("content", "fragment"), [
    (b"[" * 200_000, "invalid JSON"),                               # RecursionError
    (b'{"ATT_KAPPA": ' + b"7" * 5000 + b"}", "invalid JSON"),       # int digit limit
    (b'{"ATT_KAPPA": NaN}', "invalid JSON"),
    (b'{"ATT_KAPPA": -Infinity}', "invalid JSON"),
    (b'{"ATT_KAPPA": 0.05, "x": "\xff\xfe"}', "not UTF-8"),
    (b"\x00" * 64, "invalid JSON"),
    (b" " * (params_file.MAX_FILE_BYTES + 1), "more than"),
])
def test_hostile_content_gives_defaults_and_one_warning(tmp_path: Path, content: bytes,
                                                        fragment: str) -> None:
    path = tmp_path / "params.json"
    path.write_bytes(content)
    s, warnings = load(path)
    assert len(warnings) == 1 and fragment in warnings[0] and "defaults kept" in warnings[0]
    assert str(path) in warnings[0]
    assert [p.value for p in s] == defaults()


@pytest.mark.parametrize(("value", "fragment"), [
    ("1e308", "float32"), ("1e400", "finite"), ("-1e400", "finite"), ("[1.0]", "not a number"),
    ('{"a": 1}', "not a number"), ('"0.05"', "not a number"), ("1e-45", "below"),
])
def test_absurd_values_are_refused_by_the_store_rules(tmp_path: Path, value: str,
                                                      fragment: str) -> None:
    path = tmp_path / "params.json"
    path.write_text(f'{{"ATT_KAPPA": {value}}}')
    s, warnings = load(path)
    assert len(warnings) == 1 and "ATT_KAPPA" in warnings[0] and fragment in warnings[0]
    assert [p.value for p in s] == defaults()


def test_many_bad_entries_give_a_bounded_warning_list(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    path.write_text(json.dumps({f"NOPE_{i}": i for i in range(5000)}))
    s, warnings = load(path)
    assert len(warnings) == MAX_LOAD_WARNINGS
    assert "4991 more entries ignored" in warnings[-1]


def test_not_a_regular_file_is_refused(tmp_path: Path) -> None:
    for path in (tmp_path, Path("/dev/null")):
        s, warnings = load(path)
        assert len(warnings) == 1 and "cannot read" in warnings[0]
        assert [p.value for p in s] == defaults()


def test_a_fifo_neither_hangs_nor_is_read(tmp_path: Path) -> None:
    fifo = tmp_path / "params.json"
    os.mkfifo(fifo)
    result, error = read_fifo(fifo, params_file.read, DEADLINE_S)
    assert error is None
    data, warnings = result  # type: ignore[misc]
    assert data == {} and len(warnings) == 1 and "not a regular file" in warnings[0]


def test_a_good_file_still_loads(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    path.write_text('{"ATT_KAPPA": 0.05, "SIM_TWIST_TIME": 250}')
    s, warnings = load(path)
    assert warnings == [] and s.value("SIM_TWIST_TIME") == 250
