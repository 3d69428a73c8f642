"""The paper-style figure scales to its data (issue 12, item 9)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from sitl.figures import plot_run, unwrap_deg

N = 200
T = np.linspace(0.0, 5.0, N)


def _figure(**kwargs: object) -> object:
    euler = np.zeros((N, 3))
    euler[:, 2] = np.where(T < 2.5, 170.0 + 8.0 * T, -190.0 + 8.0 * T)  # through +-180
    euler[:, 2] = (euler[:, 2] + 180.0) % 360.0 - 180.0
    torque = np.column_stack([0.016 * np.exp(-T), -0.011 * np.exp(-T), 0.012 * np.exp(-T)])
    rates = np.radians(np.column_stack([30 * np.exp(-T), -20 * np.exp(-T), 12 * np.exp(-T)]))
    return plot_run(T, euler, np.zeros((N, 3)), rates, torque, (0.4, 0.4, 0.15),
                    (4.2, 4.2, 1.74), **kwargs)  # type: ignore[arg-type]


def test_small_torques_fill_the_panel_and_the_bounds_are_named() -> None:
    fig = _figure(kappa_nm=0.075)
    try:
        ang, rate, tq = fig.axes  # type: ignore[attr-defined]
        lo, hi = tq.get_ylim()
        assert -0.02 < lo < -0.011 and 0.016 < hi < 0.02  # not +-0.4
        assert "Gamma_bar +-0.4/0.4/0.15 N m off scale" in tq.get_title()
        assert "delivered" not in tq.get_title()  # nothing delivered is drawn
        assert "rho +-241/241/99.7 deg/s off scale" in rate.get_title()
        assert "kappa 0.075 N m" in ang.get_title() and "rho 4.2/4.2/1.74" in ang.get_title()
        yaw = np.asarray(ang.get_lines()[2].get_ydata())
        assert np.abs(np.diff(yaw)).max() < 1.0  # unwrapped: no jump of 360 deg
    finally:
        plt.close(fig)  # type: ignore[arg-type]


def test_bounds_in_view_are_drawn_and_the_settle_time_marked() -> None:
    applied = np.full((N, 3), 0.3)
    fig = _figure(applied_nm=applied, settle_time_s=1.5, gyro_range_deg_s=(40.0, 40.0, 40.0))
    try:
        ang, rate, tq = fig.axes  # type: ignore[attr-defined]
        flat = {round(float(ln.get_ydata()[0]), 6) for ln in tq.get_lines()
                if len(ln.get_ydata()) == 2 and ln.get_ydata()[0] == ln.get_ydata()[1]}
        assert {0.4, -0.4, 0.15, -0.15} <= flat and "delivered" in tq.get_title()
        gyro = [ln for ln in rate.get_lines() if ln.get_linestyle() == "-."
                and list(ln.get_xdata()) == [0, 1]]
        assert {round(float(ln.get_ydata()[0]), 6) for ln in gyro} == {40.0, -40.0}
        for ax in (ang, rate, tq):
            assert any(list(ln.get_xdata()) == [1.5, 1.5] for ln in ax.get_lines())
        assert "settled (+-5 deg) at 1.500 s" in ang.get_title()
    finally:
        plt.close(fig)  # type: ignore[arg-type]


@pytest.mark.parametrize("turns", [-2, 0, 1])
def test_unwrap_removes_whole_turns(turns: int) -> None:
    angle = np.linspace(-170.0, 890.0, 500) + 360.0 * turns
    wrapped = (angle + 180.0) % 360.0 - 180.0
    unwrapped = unwrap_deg(wrapped)
    assert np.diff(unwrapped) == pytest.approx(np.diff(angle))
