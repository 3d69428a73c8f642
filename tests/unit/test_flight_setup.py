"""The pure parts of :mod:`gcs.flight_setup`: the order of the gain sets, the setup's params,
the merged vehicle file."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from airframe.vehicle import DEFAULT_VEHICLE_FILE, load_vehicle
from autopilot.gain_params import ATT_GAIN_NAMES, gains_from
from autopilot.law import GainError, Gains
from autopilot.params import ParamStore
from gcs.flight_setup import FlightError, gain_steps, setup_params, vehicle_file_for
from mavlink_dialect.constants import seed_of
from sitl.scenario_files import load_scenario_file
from sitl.scenarios import Scenario

PAPER = Gains.paper()


def store_with(gains: Gains) -> ParamStore:
    store = ParamStore.for_vehicle(hover_thrust=0.5)
    values = dict(zip(ATT_GAIN_NAMES, (gains.kappa, *gains.rho_rad_s, *gains.gamma_max_nm),
                      strict=True))
    results = store.set_many(values)
    assume(all(r.accepted for r in results.values()))
    return store


@st.composite
def gains(draw: st.DrawFn) -> Gains:
    gmax = tuple(draw(st.floats(0.001, top)) for top in (0.44, 0.44, 0.15))  # deliverable
    top = min(gmax) / 2.0
    kappa = draw(st.floats(0.011 * top, top))
    rho = tuple(draw(st.floats(0.5, 10.0)) for _ in range(3))
    try:
        return Gains(kappa=kappa, rho_rad_s=rho, gamma_max_nm=gmax)  # type: ignore[arg-type]
    except GainError:
        assume(False)
        raise


@settings(max_examples=300, deadline=None)
@given(current=gains(), target=gains())
def test_every_step_is_accepted_by_the_autopilots_table(current: Gains, target: Gains) -> None:
    store = store_with(current)
    try:
        steps = gain_steps(current, target)
    except FlightError as exc:  # bounds 100x apart: no kappa fits every mix
        assert "smaller steps" in str(exc)
        assert min(max(a, b) for a, b in zip(current.gamma_max_nm, target.gamma_max_nm,
                                             strict=True)) > 100 * min(
            *current.gamma_max_nm, *target.gamma_max_nm) * (1 - 1e-9)
        return
    for name, value in steps:
        result = store.set(name, value)
        assert result.accepted, (name, value, result)
    got = gains_from(store.value)
    assert got.kappa == pytest.approx(target.kappa, rel=1e-6)
    assert got.gamma_max_nm == pytest.approx(target.gamma_max_nm, rel=1e-6)
    assert got.rho_rad_s == pytest.approx(target.rho_rad_s, rel=1e-6)


def test_kappa_first_when_it_drops_and_nothing_sent_when_equal() -> None:
    assert gain_steps(PAPER, PAPER) == []
    lower = Gains(kappa=0.02, rho_rad_s=PAPER.rho_rad_s, gamma_max_nm=(0.1, 0.1, 0.05))
    steps = gain_steps(PAPER, lower)
    assert steps[0] == ("ATT_KAPPA", 0.02)  # before the bounds fall below 2 kappa
    assert [n for n, _ in steps[1:]] == ["ATT_GMAX_X", "ATT_GMAX_Y", "ATT_GMAX_Z"]
    back = gain_steps(lower, PAPER)
    assert back[-1] == ("ATT_KAPPA", 0.075)  # after the bounds have risen


def test_setup_params_carry_the_scenario() -> None:
    s = Scenario(name="x", description="x", duration_s=1.0, test_stand=True,
                 rate_range_deg_s=(250.0, 260.0, 270.0))
    p = setup_params(s, seed=2**40 + 3, noise=False)
    assert seed_of(p[0], p[1]) == 2**40 + 3 and p[2:] == (0.0, 1.0, 250.0, 260.0, 270.0)
    p = setup_params(Scenario(name="y", description="y", duration_s=1.0), seed=0, noise=True)
    assert p == (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)  # 0: the vehicle's own range


def test_vehicle_file_for_merges_the_overrides(tmp_path: Path) -> None:
    spec_file = tmp_path / "heavy.toml"
    spec_file.write_text('name = "heavy"\nduration_s = 1.0\n[vehicle.body]\nmass_kg = 0.5\n'
                         '[vehicle.ahrs]\nfloat32 = false\n', encoding="utf-8")
    spec = load_scenario_file(spec_file)
    path = vehicle_file_for(spec, None, tmp_path / "vehicles")
    merged = load_vehicle(path)
    paper = load_vehicle(DEFAULT_VEHICLE_FILE)
    assert merged.mass_kg == 0.5 and merged.ahrs.float32 is False
    assert merged.inertia_kg_m2 == paper.inertia_kg_m2 and merged.geometry == paper.geometry
    assert vehicle_file_for(spec, None, tmp_path / "vehicles") == path  # same content
    assert merged == spec.vehicle()


def test_a_saturated_command_read_from_float32_is_the_bound() -> None:
    import numpy as np

    from gcs.fly import _at_bound

    f32 = float(np.float32(0.15))
    wire = np.array([[0.4000000059604645, -0.1, -f32], [0.1, 0.2, float(np.nextafter(
        np.float32(0.15), np.float32(1.0)))]])
    got = _at_bound(wire, (0.4, 0.4, 0.15))
    assert got[0].tolist() == [0.4, -0.1, -0.15]
    assert got[1, 2] > 0.15  # one float32 step beyond: kept, a violation still shows
