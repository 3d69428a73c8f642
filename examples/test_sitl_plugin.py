"""SITL regression tests with the pytest plugin: ``pytest examples/test_sitl_plugin.py``."""
# ruff: noqa: ANN001, D103 - as a newcomer writes them


def test_recovers_from_a_tilt(sitl_fly) -> None:
    flight = sitl_fly("paper-stabilization", euler_deg=[30.0, -10.0, 0.0], seed=3)
    assert flight.passed, flight.report()  # every [expect] key of the file, each one named
    assert flight.summary["settle_time_euler_s"] < 2.0
    assert abs(flight.series["gamma_nm"]).max() <= 0.4  # numpy arrays, one row per period


def test_softer_gain_still_settles(sitl_fly) -> None:
    flight = sitl_fly("paper-stabilization", kappa=0.05, duration_s=8.0, expect={
        "settle_time_s_max": 3.0, "max_error_deg_after_s": {"after_s": 4.0, "max_deg": 3.0}})
    assert flight.passed, flight.report()  # on failure: the plot and tlog paths are printed
