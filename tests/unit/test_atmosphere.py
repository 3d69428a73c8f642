"""The ISA troposphere of :mod:`autopilot.atmosphere` against tabulated values."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.atmosphere import altitude_m, pressure_pa, temperature_c


@pytest.mark.parametrize(("alt_m", "p_pa", "t_c"), [
    (0.0, 101_325.0, 15.0),
    (500.0, 95_460.8, 11.75),
    (1000.0, 89_874.6, 8.5),
    (5000.0, 54_019.9, -17.5),
])
def test_pressure_and_temperature_match_the_standard_table(alt_m: float, p_pa: float,
                                                           t_c: float) -> None:
    assert pressure_pa(alt_m) == pytest.approx(p_pa, rel=2e-5)
    assert temperature_c(alt_m) == pytest.approx(t_c, abs=1e-3)


@given(st.floats(min_value=-400.0, max_value=10_000.0))
def test_altitude_inverts_pressure(alt_m: float) -> None:
    assert altitude_m(pressure_pa(alt_m)) == pytest.approx(alt_m, abs=1e-6)


def test_one_metre_is_about_twelve_pascal_near_the_ground() -> None:
    assert pressure_pa(488.0) - pressure_pa(489.0) == pytest.approx(11.46, abs=0.02)
