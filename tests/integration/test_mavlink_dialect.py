"""Tests of the bounded_attitude MAVLink dialect and its generator."""

from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest

import mavlink_dialect
from mavlink_dialect import _codegen
from mavlink_dialect import mavlink as ml

# Values are exactly representable as float32, so round trips compare equal.
SAMPLES: dict[str, dict[str, object]] = {
    "BA_DISTURBANCE": {
        "target_system": 1,
        "target_component": 190,
        "start_time_usec": 12_345_678_901_234,
        "duration_s": 0.75,
        "torque_nm": [0.125, -0.25, 1.5],
        "force_n": [-3.0, 0.0, 9.8125],
        "frame": ml.BA_DISTURBANCE_FRAME_WORLD_NED,
        "time_base": ml.BA_DISTURBANCE_TIME_BASE_RELEASE,  # a MAVLink 2 extension field
    },
    "BA_CONTROLLER_STATUS": {
        "time_usec": 2**63 + 17,
        "gamma_unsat_nm": [0.5, -2.0, 0.0625],
        "gamma_nm": [0.5, -1.0, 0.0625],
        "saturated": ml.BA_AXIS_SATURATION_Y,
        "fault": ml.BA_CONTROLLER_FAULT_NONFINITE_INPUT | ml.BA_CONTROLLER_FAULT_AHRS_WATCHDOG,
        "kappa": 0.375,
        "lyapunov_w": 12.5,
        "period_mean_s": 0.00390625,
        "period_min_s": 0.001953125,
        "period_max_s": 0.0078125,
        "period_rms_s": 0.000244140625,
        "late_count": 7,
        "loop_count": 4_000_000_000,
        "watchdog_trips": 3_000_000_001,
    },
    "BA_LOCKSTEP": {
        "time_usec": 2**63 + 13_158,
        "target_system": 255,
        "target_component": 190,
    },
    "PROTOCOL_VERSION": {
        "version": 200,
        "min_version": 100,
        "max_version": 200,
        "spec_version_hash": [1, 2, 3, 4, 5, 6, 7, 255],
        "library_version_hash": [0, 9, 8, 7, 6, 5, 4, 3],
    },
}

COMMON_USED = [
    "HEARTBEAT",
    "STATUSTEXT",
    "COMMAND_LONG",
    "COMMAND_ACK",
    "ATTITUDE_QUATERNION",
    "SET_ATTITUDE_TARGET",
    "HIL_ACTUATOR_CONTROLS",
    "HIL_STATE_QUATERNION",
]


def message_class(name: str) -> type:
    return ml.mavlink_map[getattr(ml, f"MAVLINK_MSG_ID_{name}")]


def round_trip(name: str, values: dict[str, object]) -> object:
    cls = message_class(name)
    assert list(values) == cls.fieldnames  # constructor takes XML order
    sender = ml.MAVLink(None, srcSystem=42, srcComponent=7)
    buf = cls(*values.values()).pack(sender)
    assert buf[0] == ml.PROTOCOL_MARKER_V2
    parsed = ml.MAVLink(None).parse_buffer(buf)
    assert parsed is not None and len(parsed) == 1
    msg = parsed[0]
    assert msg.get_type() == name
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (42, 7)
    return msg


def test_samples_cover_every_message_of_ours() -> None:
    assert set(SAMPLES) == set(mavlink_dialect.dialect_messages()) | {"PROTOCOL_VERSION"}


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_round_trip(name: str) -> None:
    values = SAMPLES[name]
    msg = round_trip(name, values)
    for field, expected in values.items():
        assert getattr(msg, field) == expected, field


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_round_trip_zeros(name: str) -> None:
    # MAVLink 2 truncates trailing zero payload bytes; the parser restores them.
    cls = message_class(name)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    values = {field: [0] * lengths[field] if lengths[field] else 0 for field in cls.fieldnames}
    msg = round_trip(name, values)
    assert msg.to_dict() == {"mavpackettype": name, **values}


def test_float_fields_are_float32() -> None:
    msg = round_trip("BA_CONTROLLER_STATUS", {**SAMPLES["BA_CONTROLLER_STATUS"], "kappa": 0.1})
    assert msg.kappa == struct.unpack("<f", struct.pack("<f", 0.1))[0] != 0.1


def test_protocol_version_matches_spec() -> None:
    assert ml.MAVLINK_MSG_ID_PROTOCOL_VERSION == 300
    cls = ml.mavlink_map[300]
    assert cls.msgname == "PROTOCOL_VERSION"
    assert cls.crc_extra == 217


def test_common_messages_present_and_unchanged() -> None:
    from pymavlink.dialects.v20 import common

    for name in COMMON_USED:
        msg_id = getattr(ml, f"MAVLINK_MSG_ID_{name}")
        ours, theirs = ml.mavlink_map[msg_id], common.mavlink_map[msg_id]
        assert ours.msgname == name
        assert (ours.crc_extra, ours.fieldnames) == (theirs.crc_extra, theirs.fieldnames)
    assert set(common.mavlink_map) < set(ml.mavlink_map)


def test_our_ids_in_documented_range_and_free() -> None:
    from pymavlink.dialects.v20 import all as all_dialects
    from pymavlink.dialects.v20 import ardupilotmega, development

    ours = mavlink_dialect.dialect_messages()
    assert {"BA_DISTURBANCE", "BA_CONTROLLER_STATUS"} <= set(ours)
    rng = mavlink_dialect.MSG_ID_RANGE
    for name, msg_id in ours.items():
        assert msg_id in rng, name
        assert ml.mavlink_map[msg_id].msgname == name
        for other in (all_dialects, ardupilotmega, development):
            assert msg_id not in other.mavlink_map, (name, other.__name__)
    documented = f"{rng.start}-{rng.stop - 1}"
    assert documented in (Path(mavlink_dialect.__file__).parent / "README.md").read_text()
    assert documented in mavlink_dialect.xml_path().read_text()


def test_enums() -> None:
    assert (ml.BA_DISTURBANCE_FRAME_BODY_FRD, ml.BA_DISTURBANCE_FRAME_WORLD_NED) == (0, 1)
    assert (ml.BA_DISTURBANCE_TIME_BASE_SIMULATION, ml.BA_DISTURBANCE_TIME_BASE_RELEASE) == (0, 1)
    # time_base is an extension: the CRC_EXTRA of the fields before it, older senders' 4
    assert ml.MAVLink_ba_disturbance_message.crc_extra == 4
    assert [ml.BA_AXIS_SATURATION_X, ml.BA_AXIS_SATURATION_Y, ml.BA_AXIS_SATURATION_Z] == [1, 2, 4]
    assert ml.BA_CONTROLLER_FAULT_NONFINITE_INPUT == 1
    assert ml.BA_CONTROLLER_FAULT_AHRS_WATCHDOG == 2


def test_import_forms_give_one_module() -> None:
    import mavlink_dialect.mavlink as submodule

    assert submodule is ml is mavlink_dialect.mavlink is sys.modules["mavlink_dialect.mavlink"]
    assert ml.DIALECT == mavlink_dialect.DIALECT_NAME
    assert ml.WIRE_PROTOCOL_VERSION == "2.0"


def test_generate_is_idempotent_and_edit_regenerates(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "cache"
    first = mavlink_dialect.generate(cache)
    stat = first.stat()
    assert mavlink_dialect.generate(cache) == first
    assert (first.stat().st_ino, first.stat().st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)
    assert [p.name for p in cache.iterdir()] == [first.parent.name]  # no temp leftovers

    forced = mavlink_dialect.generate(cache, force=True)
    assert forced == first and forced.stat().st_ino != stat.st_ino

    # Edit a copy of our XML: the key changes and the new module has the edit.
    edited_dir = tmp_path / "xml"
    shutil.copytree(mavlink_dialect.xml_dir(), edited_dir)
    main = edited_dir / mavlink_dialect.xml_path().name
    main.write_text(main.read_text().replace("Mean control loop period.", "EDITED mean period."))
    monkeypatch.setattr(_codegen, "_XML_DIR", edited_dir)
    second = mavlink_dialect.generate(cache)
    assert second != first and second.parent.parent == cache
    assert "EDITED mean period." in second.read_text()
    assert "EDITED" not in first.read_text()
    assert mavlink_dialect.generate(cache) == second


def test_falls_back_to_user_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "readonly"
    blocker.write_text("a file, so no directory can be created below it")
    monkeypatch.delenv(_codegen.CACHE_DIR_ENV, raising=False)
    monkeypatch.setattr(_codegen, "_PACKAGE_CACHE", blocker / "_generated")
    monkeypatch.setattr(_codegen, "_user_cache_dir", lambda: tmp_path / "user")
    path = mavlink_dialect.generate()
    assert path.parent.parent == tmp_path / "user" and path.is_file()


def test_fast_crc_in_use() -> None:
    pytest.importorskip("fastcrc")
    assert ml.x25crc is ml._x25crc_fast


def test_pymavlink_version_is_part_of_key(monkeypatch: pytest.MonkeyPatch) -> None:
    key = _codegen.collect_inputs().key
    monkeypatch.setattr(_codegen, "pymavlink_version", lambda: "0.0.0-test")
    assert _codegen.collect_inputs().key != key


def _definitions_with(tmp_path: Path, names: tuple[str, ...]) -> Path:
    """The shipped definitions, with the compat XML's messages ``names`` and all its enums
    added upstream."""
    shipped = mavlink_dialect.definitions_dir()
    defs = tmp_path / "defs"
    defs.mkdir()
    for name in ("common.xml", "standard.xml", "minimal.xml"):
        shutil.copy(shipped / name, defs / name)
    compat = (mavlink_dialect.xml_dir() / _codegen.COMPAT_XML).read_text()
    messages = ""
    for name in names:
        start = compat.index(f'name="{name}"')
        start = compat.rindex("<message ", 0, start)
        messages += compat[start:compat.index("</message>", start) + len("</message>")]
    enums = compat[compat.index("<enums>") + len("<enums>"):compat.index("</enums>")]
    minimal = (defs / "minimal.xml").read_text()
    assert minimal.count("</messages>") == 1 and minimal.count("</enums>") == 1
    minimal = minimal.replace("</enums>", enums + "</enums>")
    (defs / "minimal.xml").write_text(minimal.replace("</messages>", messages + "</messages>"))
    return defs


COMPAT_MESSAGES = ("PROTOCOL_VERSION", "COMPONENT_INFORMATION", "COMPONENT_METADATA",
                   "AVAILABLE_MODES", "CURRENT_MODE", "AVAILABLE_MODES_MONITOR", "ESC_INFO",
                   "ESC_STATUS")


def test_upstream_messages_of_the_compat_xml_are_dropped_one_by_one(tmp_path: Path) -> None:
    defs = _definitions_with(tmp_path, ("PROTOCOL_VERSION",))
    inputs = _codegen.collect_inputs(defs)
    assert inputs.with_compat
    kept = inputs.files[_codegen.COMPAT_XML].decode()
    assert 'name="PROTOCOL_VERSION"' not in kept and 'name="COMPONENT_METADATA"' in kept
    assert 'name="ESC_FAILURE_FLAGS"' not in kept  # upstream's enum, not ours twice
    module = _codegen.load(tmp_path / "cache", definitions=defs, module_name="_ba_upstream_one")
    assert module.mavlink_map[300].crc_extra == 217  # upstream's, from minimal.xml
    assert module.mavlink_map[397].crc_extra == 182  # ours, as upstream defines it
    assert module.mavlink_map[395].crc_extra == 0


def test_upstream_protocol_version_does_not_clash(tmp_path: Path) -> None:
    defs = _definitions_with(tmp_path, COMPAT_MESSAGES)
    inputs = _codegen.collect_inputs(defs)
    assert not inputs.with_compat and _codegen.COMPAT_XML not in inputs.files
    module = _codegen.load(tmp_path / "cache", definitions=defs, module_name="_ba_upstream_pv")
    assert module.mavlink_map[300].msgname == "PROTOCOL_VERSION"
    assert module.mavlink_map[300].crc_extra == 217
    assert module.mavlink_map[397].crc_extra == 182
    assert module.MAVLINK_MSG_ID_BA_DISTURBANCE == ml.MAVLINK_MSG_ID_BA_DISTURBANCE

    # Without dropping our copy, mavgen rejects the duplicate id (our compat's enums left
    # out: the fake upstream has them too, and mavgen would stop at those first).
    files = dict(inputs.files)
    files[mavlink_dialect.xml_path().name] = mavlink_dialect.xml_path().read_bytes()
    compat = (mavlink_dialect.xml_dir() / _codegen.COMPAT_XML).read_text(encoding="utf-8")
    files[_codegen.COMPAT_XML] = re.sub(r"<enums>.*?</enums>", "", compat,
                                        flags=re.DOTALL).encode()
    clash = _codegen.Inputs(files=files, key="clash", with_compat=True)
    with pytest.raises(mavlink_dialect.DialectError, match="Duplicate message id 300"):
        _codegen.run_mavgen(clash, tmp_path / f"{mavlink_dialect.DIALECT_NAME}.py")


def test_concurrent_first_import(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    env = {**os.environ, _codegen.CACHE_DIR_ENV: str(cache)}
    code = "import mavlink_dialect.mavlink as m; print(m.__file__)"
    root = Path(mavlink_dialect.__file__).parent.parent
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code], env=env, cwd=root, stdout=subprocess.PIPE, text=True
        )
        for _ in range(3)
    ]
    outputs = [p.communicate(timeout=60)[0].strip() for p in procs]
    assert [p.returncode for p in procs] == [0] * 3
    assert len(set(outputs)) == 1 and outputs[0].startswith(str(cache))
    entries = list(cache.iterdir())
    assert len(entries) == 1
    assert sorted(p.name for p in entries[0].iterdir() if p.name != "__pycache__") == [
        f"{mavlink_dialect.DIALECT_NAME}.py"
    ]


def test_check_passes() -> None:
    assert _codegen.check() == []


def test_check_catches_id_outside_range(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    edited_dir = tmp_path / "xml"
    shutil.copytree(mavlink_dialect.xml_dir(), edited_dir)
    main = edited_dir / mavlink_dialect.xml_path().name
    main.write_text(main.read_text().replace('id="61001"', 'id="60999"'))
    monkeypatch.setattr(_codegen, "_XML_DIR", edited_dir)
    problems = _codegen.check()
    assert len(problems) == 1 and "BA_CONTROLLER_STATUS: id 60999" in problems[0]


def test_install_as_pymavlink_dialect(tmp_path: Path) -> None:
    from pymavlink import mavutil

    saved = (os.environ.get("MAVLINK20"), mavutil.current_dialect)
    try:
        module = mavlink_dialect.install_as_pymavlink_dialect()
        assert module is ml and mavutil.mavlink is ml
        assert sys.modules[f"pymavlink.dialects.v20.{mavlink_dialect.DIALECT_NAME}"] is ml
        assert os.environ["MAVLINK20"] == "1"

        sender = ml.MAVLink(None, srcSystem=3, srcComponent=1)
        raw = tmp_path / "stream.mavlink"  # not .bin/.log: those are other formats
        values = SAMPLES["BA_CONTROLLER_STATUS"]
        raw.write_bytes(ml.MAVLink_ba_controller_status_message(*values.values()).pack(sender))
        conn = mavutil.mavlink_connection(
            str(raw), dialect=mavlink_dialect.DIALECT_NAME, notimestamps=True
        )
        try:
            msg = conn.recv_match(type="BA_CONTROLLER_STATUS")
        finally:
            conn.close()
        assert msg is not None and msg.loop_count == values["loop_count"]
    finally:
        if saved[0] is None:
            os.environ.pop("MAVLINK20", None)
        else:
            os.environ["MAVLINK20"] = saved[0]
        mavutil.set_dialect(saved[1])
