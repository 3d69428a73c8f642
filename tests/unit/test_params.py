"""The parameter store: table, PARAM_SET rules (Theorem 1 among them), wire encoding, file."""

from __future__ import annotations

import json
import math
import os
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.law import Gains
from autopilot.param_table import ParamDef, default_params
from autopilot.params import ParamStore
from mavlink_dialect import mavlink
from mavlink_dialect.params_wire import (
    INT32_MAX,
    INT32_MIN,
    ParamType,
    decode_wire,
    encode_wire,
    is_signalling_nan_pattern,
    to_float32,
)

HOVER = 0.4321
NAMES = ("ATT_KAPPA", "ATT_RHO_X", "ATT_RHO_Y", "ATT_RHO_Z", "ATT_GMAX_X", "ATT_GMAX_Y",
         "ATT_GMAX_Z", "ATT_SIGN_SEL", "COM_OF_LOSS_T", "COM_LS_GCS_T",
         "MPC_THR_HOVER",
         # the vertical controller (autopilot.param_table.vertical_params)
         "MPC_Z_P", "MPC_Z_VEL_P_ACC", "MPC_Z_VEL_I_ACC", "MPC_Z_VEL_D_ACC",
         "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_THR_MIN", "MPC_THR_MAX", "MPC_HOLD_DZ",
         "MPC_LAND_SPEED",
         # the sticks (autopilot.param_table.manual_params)
         "RC_MAP_ROLL", "RC_MAP_PITCH", "RC_MAP_THROTTLE", "RC_MAP_YAW", "MPC_MAN_TILT_MAX",
         "MPC_MAN_Y_MAX", "COM_RC_LOSS_T",
         "MAV_SYS_ID", "SYS_AUTOSTART", "SIM_TWIST_X", "SIM_TWIST_Y", "SIM_TWIST_Z",
         "SIM_TWIST_TIME", "SYS_FAILURE_EN")


def store() -> ParamStore:
    return ParamStore.for_vehicle(hover_thrust=HOVER)


def f32_bits(x: float) -> bytes:
    return struct.pack("<f", x)


def through_pymavlink_param_value(wire: float, param_type: int) -> float:
    """``wire`` after a PARAM_VALUE pack by one MAVLink instance and parse by another."""
    msg = mavlink.MAVLink_param_value_message(b"TEST_PARAM", wire, param_type, 16, 3)
    buf = msg.pack(mavlink.MAVLink(None, 1, 1))
    parsed = mavlink.MAVLink(None, 2, 1).parse_buffer(buf)
    assert parsed is not None and len(parsed) == 1
    assert parsed[0].get_type() == "PARAM_VALUE"
    return parsed[0].param_value


def through_pymavlink_param_set(wire: float, param_type: int) -> float:
    msg = mavlink.MAVLink_param_set_message(1, 1, b"TEST_PARAM", wire, param_type)
    buf = msg.pack(mavlink.MAVLink(None, 255, 190))
    parsed = mavlink.MAVLink(None, 1, 1).parse_buffer(buf)
    assert parsed is not None and len(parsed) == 1
    return parsed[0].param_value


# ----------------------------------------------------------------------------- table
def test_table_order_types_and_defaults() -> None:
    s = store()
    assert s.names == NAMES
    assert s.count == len(NAMES)
    assert all(len(n) <= 16 for n in s.names)
    for i, name in enumerate(NAMES):
        assert s.index_of(name) == i
        p = s.get_index(i)
        assert p is not None and p.name == name and p.index == i
        assert s.get(name) == p
    ints = {"ATT_SIGN_SEL", "MAV_SYS_ID", "SYS_AUTOSTART", "SIM_TWIST_TIME", "SYS_FAILURE_EN",
            *(n for n in NAMES if n.startswith("RC_MAP_"))}
    for d in s.definitions:
        assert d.type == (ParamType.INT32 if d.name in ints else ParamType.REAL32)
        assert isinstance(s.value(d.name), int if d.name in ints else float)
    assert s.value("SYS_AUTOSTART") == 4001
    assert s.value("MAV_SYS_ID") == 1
    assert s.value("ATT_SIGN_SEL") == 1
    assert s.value("SIM_TWIST_TIME") == 0
    assert s.value("SIM_TWIST_X") == 0.0
    assert s.value("COM_OF_LOSS_T") == to_float32(0.5)
    assert s.value("MPC_THR_HOVER") == to_float32(HOVER)
    # PX4's defaults of the vertical controller (mc_pos_control)
    for name, px4 in (("MPC_Z_P", 1.0), ("MPC_Z_VEL_P_ACC", 4.0), ("MPC_Z_VEL_I_ACC", 2.0),
                      ("MPC_Z_VEL_D_ACC", 0.0), ("MPC_Z_VEL_MAX_UP", 3.0),
                      ("MPC_Z_VEL_MAX_DN", 1.5), ("MPC_THR_MIN", 0.12), ("MPC_THR_MAX", 1.0),
                      ("MPC_HOLD_DZ", 0.1), ("MPC_LAND_SPEED", 0.7)):
        assert s.value(name) == to_float32(px4), name
        assert (d := s.definition(name)) is not None and d.reason, name


def test_param_types_are_mavlink_types() -> None:
    assert ParamType.INT32 == mavlink.MAV_PARAM_TYPE_INT32 == 6
    assert ParamType.REAL32 == mavlink.MAV_PARAM_TYPE_REAL32 == 9


def test_default_gains_are_the_papers_in_float32() -> None:
    s = store()
    g, paper = s.gains(), Gains.paper()
    assert g.kappa == to_float32(paper.kappa)
    assert g.rho_rad_s == tuple(to_float32(r) for r in paper.rho_rad_s)
    assert g.gamma_max_nm == tuple(to_float32(m) for m in paper.gamma_max_nm)
    assert math.isclose(g.kappa, 0.075, rel_tol=1e-7)
    assert s.sign_selection is True


def test_table_takes_vehicle_and_gain_defaults() -> None:
    gains = Gains(kappa=0.1, rho_rad_s=(3.0, 3.0, 1.0), gamma_max_nm=(0.5, 0.5, 0.2))
    s = ParamStore(default_params(hover_thrust=0.6, gains=gains, sign_selection=False,
                                  system_id=7))
    assert s.gains().kappa == to_float32(0.1)
    assert s.gains().gamma_max_nm[2] == to_float32(0.2)
    assert s.sign_selection is False
    assert s.value("MAV_SYS_ID") == 7
    assert s.value("MPC_THR_HOVER") == to_float32(0.6)


def test_unknown_lookups_give_none() -> None:
    s = store()
    assert s.index_of("NOPE") is None
    assert s.get("NOPE") is None
    assert s.get_index(-1) is None
    assert s.get_index(len(NAMES)) is None
    assert s.get("att_kappa") is None  # names are case-sensitive, as PX4's


def test_invalid_tables_are_refused() -> None:
    with pytest.raises(ValueError, match="MPC_THR_HOVER"):
        ParamStore.for_vehicle(hover_thrust=1.5)
    with pytest.raises(ValueError, match="16"):
        ParamDef("A_NAME_OF_17_CHAR", ParamType.INT32, 0, "too long")
    d = ParamDef("X", ParamType.INT32, 0, "x")
    with pytest.raises(ValueError, match="duplicate"):
        ParamStore([d, d])


def test_iteration_lists_every_param_in_index_order() -> None:
    s = store()
    assert [p.name for p in s] == list(NAMES)
    assert [p.index for p in s] == list(range(len(NAMES)))


# ----------------------------------------------------------------------------- set rules
@pytest.mark.parametrize(("name", "value", "fragment"), [
    ("NOPE", 1.0, "unknown"),
    ("ATT_RHO_X", math.nan, "finite"),
    ("ATT_RHO_X", math.inf, "finite"),
    ("SIM_TWIST_X", -math.inf, "finite"),
    ("SIM_TWIST_X", "0.1", "not a number"),
    ("ATT_SIGN_SEL", True, "not a number"),
    ("MAV_SYS_ID", 2.5, "integer"),
    ("MAV_SYS_ID", 0, "outside"),
    ("MAV_SYS_ID", 251, "outside"),
    ("ATT_SIGN_SEL", 2, "outside"),
    ("MPC_THR_HOVER", 1.01, "outside"),
    ("MPC_THR_HOVER", -0.01, "outside"),
    ("SIM_TWIST_TIME", -1, "outside"),
    ("SIM_TWIST_Y", 1e39, "float32"),
    ("SYS_AUTOSTART", 4002, "read-only"),
])
def test_set_refusals_keep_the_value(name: str, value: object, fragment: str) -> None:
    s = store()
    before = s.get(name)
    result = s.set(name, value)
    assert not result.accepted
    assert not result.changed
    assert result.reason is not None and fragment in result.reason
    assert s.get(name) == before
    assert result.value == (None if before is None else before.value)


def test_set_accepts_and_reports_change() -> None:
    s = store()
    r = s.set("MAV_SYS_ID", 2.0)  # integral float from a CLI
    assert r.accepted and r.changed and r.value == 2 and isinstance(r.value, int)
    assert s.value("MAV_SYS_ID") == 2
    again = s.set("MAV_SYS_ID", 2)
    assert again.accepted and not again.changed
    r = s.set("SIM_TWIST_Z", 0.1)
    assert r.accepted and r.value == to_float32(0.1)
    assert s.set("SIM_TWIST_Z", to_float32(0.1)).changed is False


def test_read_only_accepts_its_own_value() -> None:
    s = store()
    r = s.set("SYS_AUTOSTART", 4001)
    assert r.accepted and not r.changed and r.reason is None


def test_sign_selection_follows_param() -> None:
    s = store()
    assert s.set("ATT_SIGN_SEL", 0).accepted
    assert s.sign_selection is False
    assert s.set("ATT_SIGN_SEL", 1).accepted
    assert s.sign_selection is True


# ----------------------------------------------------------------------------- Theorem 1
@pytest.mark.parametrize(("name", "value"), [
    ("ATT_KAPPA", 0.0751),     # > min(gamma_max)/2 = 0.075
    ("ATT_KAPPA", 0.0),
    ("ATT_KAPPA", -0.01),
    ("ATT_RHO_X", 0.0),
    ("ATT_RHO_Z", -1.0),
    ("ATT_GMAX_Y", 0.0),
    ("ATT_GMAX_Z", 0.1),       # makes min(gamma_max)/2 = 0.05 < kappa
])
def test_gains_breaking_theorem_1_are_refused(name: str, value: float) -> None:
    s = store()
    gains_before = s.gains()
    r = s.set(name, value)
    assert not r.accepted
    assert r.reason is not None and "Theorem 1" in r.reason
    assert s.gains() == gains_before


def test_theorem_1_bound_is_reachable_in_float32() -> None:
    s = store()
    assert s.set("ATT_GMAX_Z", 0.4).accepted
    r = s.set("ATT_KAPPA", 0.2)  # exactly min(gamma_max)/2, after float32 rounding too
    assert r.accepted, r.reason
    assert s.gains().kappa == to_float32(0.2)
    assert not s.set("ATT_KAPPA", 0.2000001).accepted


@settings(max_examples=150, deadline=None)
@given(name=st.sampled_from(["ATT_KAPPA", "ATT_RHO_X", "ATT_RHO_Y", "ATT_RHO_Z",
                             "ATT_GMAX_X", "ATT_GMAX_Y", "ATT_GMAX_Z"]),
       value=st.floats(-1.0, 12.0, allow_nan=False))
def test_gain_set_accepted_iff_theorem_1_and_range_hold(name: str, value: float) -> None:
    s = store()
    candidate = {n: s.value(n) for n in ("ATT_KAPPA", "ATT_RHO_X", "ATT_RHO_Y", "ATT_RHO_Z",
                                         "ATT_GMAX_X", "ATT_GMAX_Y", "ATT_GMAX_Z")}
    candidate[name] = to_float32(value)
    # Theorem 1 of the paper, on the float32 values the store holds (not via Gains, the code
    # under test): rho_i > 0, gamma_max_i > 0 and 0 < kappa <= min(gamma_max) / 2.
    kappa = candidate["ATT_KAPPA"]
    rho = [candidate[f"ATT_RHO_{axis}"] for axis in "XYZ"]
    gamma_max = [candidate[f"ATT_GMAX_{axis}"] for axis in "XYZ"]
    valid = min(rho) > 0.0 and min(gamma_max) > 0.0 and 0.0 < kappa <= min(gamma_max) / 2.0
    # The documented floor of kappa: 1 % of Theorem 1's maximum (autopilot.params).
    valid = valid and kappa >= 0.01 * min(gamma_max) / 2.0 * (1.0 - 2.0**-22)
    d = s.definition(name)
    assert d is not None and d.max is not None and d.min is not None
    in_range = to_float32(d.min) <= to_float32(value) <= to_float32(d.max)
    r = s.set(name, value)
    assert r.accepted == (valid and in_range)
    if r.accepted:
        s.gains()  # still a valid Gains


def test_set_many_checks_gains_together() -> None:
    s = store()
    assert not s.set("ATT_KAPPA", 0.15).accepted  # alone it breaks Theorem 1
    results = s.set_many({"ATT_KAPPA": 0.15, "ATT_GMAX_Z": 0.3, "SIM_TWIST_X": 0.2})
    assert all(r.accepted for r in results.values())
    assert s.gains().kappa == to_float32(0.15)
    bad = s.set_many({"ATT_KAPPA": 0.2, "ATT_GMAX_X": 0.3, "MAV_SYS_ID": 3})
    assert not bad["ATT_KAPPA"].accepted and not bad["ATT_GMAX_X"].accepted
    assert "Theorem 1" in (bad["ATT_KAPPA"].reason or "")
    assert bad["MAV_SYS_ID"].accepted
    assert s.gains().kappa == to_float32(0.15)
    assert s.value("ATT_GMAX_X") == to_float32(0.4)


# ----------------------------------------------------------------------------- listeners
def test_listeners_see_accepted_changes_only() -> None:
    s = store()
    seen: list[tuple[str, float]] = []
    s.on_change(lambda name, value: seen.append((name, value)))
    s.set("ATT_KAPPA", 0.05)
    s.set("ATT_KAPPA", 0.05)     # no change
    s.set("ATT_KAPPA", 1.0)      # refused
    s.set("NOPE", 1.0)           # unknown
    assert seen == [("ATT_KAPPA", to_float32(0.05))]


def test_listener_sees_consistent_gains_in_set_many() -> None:
    s = store()
    kappas: list[float] = []
    s.on_change(lambda name, value: kappas.append(s.gains().kappa))
    s.set_many({"ATT_KAPPA": 0.15, "ATT_GMAX_Z": 0.3})
    assert kappas == [to_float32(0.15), to_float32(0.15)]


# ----------------------------------------------------------------------------- wire
int32s = st.integers(INT32_MIN, INT32_MAX)


@settings(max_examples=400, deadline=None)
@given(value=int32s)
def test_int32_wire_round_trip_through_pymavlink(value: int) -> None:
    if is_signalling_nan_pattern(value):
        with pytest.raises(ValueError, match="signalling"):
            encode_wire(value, ParamType.INT32)
        return
    wire = encode_wire(value, ParamType.INT32)
    assert f32_bits(wire) == struct.pack("<i", value)
    assert decode_wire(wire, ParamType.INT32) == value
    back = through_pymavlink_param_value(wire, ParamType.INT32)
    assert f32_bits(back) == f32_bits(wire)  # bit-exact (NaN != NaN, so compare bytes)
    assert decode_wire(back, ParamType.INT32) == value
    assert decode_wire(through_pymavlink_param_set(wire, ParamType.INT32),
                       ParamType.INT32) == value


@pytest.mark.parametrize("value", [
    0, 1, -1, -2, 4001, INT32_MIN, INT32_MAX,
    0x7F800000,              # +inf pattern
    -8388608,                # 0xFF800000, -inf pattern
    0x7FC00000,              # quiet NaN
    -4194304,                # 0xFFC00000, quiet NaN
    0x7FFFFFFF, -1,          # quiet NaNs with full payload
])
def test_int32_edge_patterns_survive_pymavlink(value: int) -> None:
    wire = encode_wire(value, ParamType.INT32)
    back = through_pymavlink_param_value(wire, ParamType.INT32)
    assert decode_wire(back, ParamType.INT32) == value


def test_minus_one_is_a_nan_on_the_wire() -> None:
    assert math.isnan(encode_wire(-1, ParamType.INT32))


@pytest.mark.parametrize("value", [0x7F800001, 0x7FBFFFFF, -8388607, -4194305, 0x7FA00000])
def test_signalling_nan_patterns_are_refused(value: int) -> None:
    assert is_signalling_nan_pattern(value)
    with pytest.raises(ValueError, match="signalling"):
        encode_wire(value, ParamType.INT32)
    s = ParamStore([ParamDef("WIDE", ParamType.INT32, 0, "no range")])
    r = s.set("WIDE", value)
    assert not r.accepted and "MAVLink" in (r.reason or "")


@settings(max_examples=200, deadline=None)
@given(value=int32s)
def test_signalling_nan_predicate_matches_the_float32_bits(value: int) -> None:
    (f,) = struct.unpack("<f", struct.pack("<i", value))
    bits = value & 0xFFFFFFFF
    expected = math.isnan(f) and not bits & 0x00400000
    assert is_signalling_nan_pattern(value) == expected


def test_no_parameter_range_contains_a_signalling_nan() -> None:
    snan_ranges = ((0x7F800001, 0x7FBFFFFF), (-8388607, -4194305))
    for d in store().definitions:
        if d.type == ParamType.INT32:
            assert d.min is not None and d.max is not None
            for lo, hi in snan_ranges:
                assert d.max < lo or d.min > hi, d.name


@settings(max_examples=300, deadline=None)
@given(value=st.floats(width=32, allow_nan=False))
def test_real32_wire_round_trip_through_pymavlink(value: float) -> None:
    wire = encode_wire(value, ParamType.REAL32)
    assert wire == value
    back = through_pymavlink_param_value(wire, ParamType.REAL32)
    assert f32_bits(back) == f32_bits(value)
    assert decode_wire(back, ParamType.REAL32) == value


def test_real32_encoding_rounds_to_float32() -> None:
    assert encode_wire(0.1, ParamType.REAL32) == to_float32(0.1) != 0.1
    with pytest.raises(ValueError):
        encode_wire(1e39, ParamType.REAL32)


def test_int32_encoding_refuses_non_int32() -> None:
    for bad in (2.5, 2**31, INT32_MIN - 1, math.nan):
        with pytest.raises(ValueError):
            encode_wire(bad, ParamType.INT32)


def test_param_wire_and_set_from_wire() -> None:
    s = store()
    p = s.get("MAV_SYS_ID")
    assert p is not None and p.wire == encode_wire(1, ParamType.INT32)
    r = s.set_from_wire("MAV_SYS_ID", encode_wire(5, ParamType.INT32))
    assert r.accepted and s.value("MAV_SYS_ID") == 5
    # a C-cast 5.0 is not byte-wise 5: it decodes to 1084227584, out of range
    assert not s.set_from_wire("MAV_SYS_ID", 5.0).accepted
    r = s.set_from_wire("SIM_TWIST_Y", through_pymavlink_param_set(0.25, ParamType.REAL32))
    assert r.accepted and s.value("SIM_TWIST_Y") == 0.25
    assert not s.set_from_wire("NOPE", 0.0).accepted
    assert not s.set_from_wire("SIM_TWIST_Y", math.nan).accepted


# ----------------------------------------------------------------------------- persistence
def test_save_writes_only_changed_values(tmp_path: os.PathLike[str]) -> None:
    s = store()
    path = os.path.join(tmp_path, "params.json")
    s.save(path)
    with open(path, encoding="utf-8") as f:
        assert json.load(f) == {}
    s.set("SIM_TWIST_X", 0.1)
    s.set("MAV_SYS_ID", 3)
    s.save(path)
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    assert data == {"MAV_SYS_ID": 3, "SIM_TWIST_X": 0.1}  # shortest float32 decimal
    assert list(data) == ["MAV_SYS_ID", "SIM_TWIST_X"]    # index order
    assert sorted(os.listdir(tmp_path)) == ["params.json"]  # no temporary left


def test_save_replaces_an_existing_file(tmp_path: os.PathLike[str]) -> None:
    path = os.path.join(tmp_path, "params.json")
    with open(path, "w", encoding="utf-8") as f:
        f.write("old content that is not JSON")
    s = store()
    s.set("SIM_TWIST_TIME", 250)
    s.save(path)
    with open(path, encoding="utf-8") as f:
        assert json.load(f) == {"SIM_TWIST_TIME": 250}


def test_save_then_load_restores_values(tmp_path: os.PathLike[str]) -> None:
    path = os.path.join(tmp_path, "p.json")
    a = store()
    assert all(r.accepted for r in a.set_many(
        {"ATT_KAPPA": 0.15, "ATT_GMAX_Z": 0.3, "ATT_SIGN_SEL": 0, "COM_OF_LOSS_T": 1.0,
         "SIM_TWIST_Z": -0.123456789}).values())
    a.save(path)
    b = store()
    assert b.load(path) == []
    assert [p.value for p in b] == [p.value for p in a]
    assert b.gains() == a.gains()


@settings(max_examples=60, deadline=None)
@given(value=st.floats(-10.0, 10.0, width=32))
def test_any_float32_survives_save_and_load(tmp_path_factory: pytest.TempPathFactory,
                                            value: float) -> None:
    path = tmp_path_factory.mktemp("p") / "p.json"
    a = store()
    assert a.set("SIM_TWIST_X", value).accepted
    a.save(path)
    b = store()
    assert b.load(path) == []
    assert b.value("SIM_TWIST_X") == a.value("SIM_TWIST_X")


def test_load_missing_file_is_silent(tmp_path: os.PathLike[str]) -> None:
    s = store()
    assert s.load(os.path.join(tmp_path, "absent.json")) == []
    assert [p.value for p in s] == [p.value for p in store()]


@pytest.mark.parametrize("content", ["{not json", "[1, 2]", "3", ""])
def test_load_invalid_file_warns_and_keeps_defaults(tmp_path: os.PathLike[str],
                                                    content: str) -> None:
    path = os.path.join(tmp_path, "p.json")
    with open(path, "w", encoding="utf-8") as f:
        f.write(content)
    s = store()
    warnings = s.load(path)
    assert len(warnings) == 1 and "defaults kept" in warnings[0]
    assert [p.value for p in s] == [p.value for p in store()]


def test_load_unreadable_file_warns(tmp_path: os.PathLike[str]) -> None:
    s = store()
    warnings = s.load(tmp_path)  # a directory: exists but cannot be read as a file
    assert len(warnings) == 1 and "cannot read" in warnings[0]


def test_load_ignores_unknown_and_refused_values(tmp_path: os.PathLike[str]) -> None:
    path = os.path.join(tmp_path, "p.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump({"ATT_KAPPA": 0.5, "NOT_A_PARAM": 1, "MAV_SYS_ID": 4,
                   "SIM_TWIST_TIME": 1.5, "SIM_TWIST_X": 0.3}, f)
    s = store()
    warnings = s.load(path)
    assert len(warnings) == 3
    assert any("NOT_A_PARAM" in w and "unknown" in w for w in warnings)
    assert any("ATT_KAPPA" in w and "Theorem 1" in w for w in warnings)
    assert any("SIM_TWIST_TIME" in w and "integer" in w for w in warnings)
    assert s.value("MAV_SYS_ID") == 4
    assert s.value("SIM_TWIST_X") == to_float32(0.3)
    assert s.gains() == store().gains()


def test_load_applies_coupled_gains_in_one_go(tmp_path: os.PathLike[str]) -> None:
    path = os.path.join(tmp_path, "p.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump({"ATT_KAPPA": 0.2, "ATT_GMAX_X": 0.5, "ATT_GMAX_Y": 0.5,
                   "ATT_GMAX_Z": 0.4}, f)
    s = store()
    assert s.load(path) == []
    assert s.gains().kappa == to_float32(0.2)
