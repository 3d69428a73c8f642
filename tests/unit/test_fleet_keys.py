"""``sitl fleet --signing-key FILE``: each vehicle's own key file (sitl/fleet.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavlink_dialect.signing import KeyFile
from sitl.fleet import FleetError, vehicle_key_file, vehicle_key_files

KEY, OTHER = bytes(range(32)), bytes(range(1, 33))


def fleet_file(tmp_path: Path, key: bytes = KEY, timestamp: int = 1000) -> Path:
    path = tmp_path / "fleet.key"
    KeyFile(path).set_key(key, timestamp)
    return path


def test_a_new_vehicle_gets_the_fleets_key_and_timestamp(tmp_path: Path) -> None:
    path = fleet_file(tmp_path)
    files, differ = vehicle_key_files(path, [1, 2])
    assert files == {1: tmp_path / "fleet-sys1.key", 2: tmp_path / "fleet-sys2.key"}
    assert differ == []
    for file in files.values():
        own = KeyFile.load(file, must_exist=True)
        assert own.key == KEY and own.timestamp >= 1000
        assert file.stat().st_mode & 0o777 == 0o600


def test_a_vehicle_keeps_a_key_set_or_removed_since_and_says_so(tmp_path: Path) -> None:
    path = fleet_file(tmp_path)
    vehicle_key_files(path, [1, 2, 3])
    KeyFile.load(vehicle_key_file(path, 2)).set_key(OTHER)  # SETUP_SIGNING on vehicle 2
    KeyFile.load(vehicle_key_file(path, 3)).set_key(None)  # and signing off on vehicle 3
    files, differ = vehicle_key_files(path, [1, 2, 3])
    assert [KeyFile.load(files[s]).key for s in (1, 2, 3)] == [KEY, OTHER, None]
    assert len(differ) == 2
    assert differ[0].startswith("vehicle 2 keeps a key of its own in ") and "delete" in differ[0]
    assert differ[1].startswith("vehicle 3 keeps no key (signing off) in ")


def test_a_vehicle_file_that_cannot_be_written_is_one_error(tmp_path: Path) -> None:
    path = fleet_file(tmp_path)
    vehicle_key_file(path, 1).mkdir()
    with pytest.raises(FleetError, match="fleet-sys1.key"):
        vehicle_key_files(path, [1])


def test_the_fleet_key_is_not_given_to_the_autopilots_by_hand(tmp_path: Path) -> None:
    import argparse

    from sitl.fleet import add_parser, config_from_args

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers())
    path = fleet_file(tmp_path)
    args = parser.parse_args(["fleet", "--count", "2", "--signing-key", str(path),
                              f"--autopilot-arg=--signing-key={path}"])
    with pytest.raises(ValueError, match="not as --autopilot-arg"):
        config_from_args(args)
    ok = parser.parse_args(["fleet", "--count", "2", "--signing-key", str(path)])
    assert config_from_args(ok).signing_key == path
