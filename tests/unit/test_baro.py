"""The barometer model (:mod:`sitl.baro`), its HIL_SENSOR and its ``[baro]`` vehicle table."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from airframe.vehicle import DEFAULT_VEHICLE_FILE, BaroParams, VehicleError, load_vehicle
from autopilot import atmosphere
from mavlink_dialect import mavlink
from mavlink_dialect.constants import HOME_ALT_MM
from sitl.baro import Baro, due, true_pressure_pa
from sitl.hil_messages import hil_sensor
from sitl.sim_core import ServeConfig, SimCore

VEHICLE = load_vehicle()
RATE_HZ = VEHICLE.ahrs.rate_hz
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def baro(seed: int = 0, **changes: float) -> Baro:
    return Baro(dataclasses.replace(BaroParams(), **changes), np.random.default_rng([seed, 1]),
                RATE_HZ)


def pressures(b: Baro, n: int, height_m: float = 10.0) -> list[float]:
    out = []
    for _ in range(n):
        s = b.step(height_m)
        if s is not None:
            out.append(s.pressure_pa)
    return out


def test_pressure_of_a_known_height() -> None:
    # ISA table (ICAO Doc 7488): 500 m AMSL 954.61 hPa, sea level 1013.25 hPa; home is 488 m.
    assert true_pressure_pa(500.0 - HOME_ALT_MM / 1000.0) == pytest.approx(95_461.0, abs=2.0)
    assert true_pressure_pa(-HOME_ALT_MM / 1000.0) == pytest.approx(101_325.0, abs=1e-6)
    s = baro(noise_pa=0.0).step(12.0)
    assert s is not None
    assert s.pressure_alt_m == pytest.approx(500.0, abs=1e-6)
    assert s.temperature_c == pytest.approx(15.0 - 6.5 * 0.5, abs=1e-9)


def test_noise_statistics_are_the_sigma_asked_for() -> None:
    n, sigma = 20_000, 3.0
    err = np.array(pressures(baro(7, noise_pa=sigma), n)) - true_pressure_pa(10.0)
    assert len(err) == n
    assert abs(err.mean()) < 4.0 * sigma / math.sqrt(n)
    assert err.std() == pytest.approx(sigma, rel=0.03)
    assert abs(np.corrcoef(err[:-1], err[1:])[0, 1]) < 0.03  # white


def test_bias_drift_and_quantisation() -> None:
    truth = true_pressure_pa(10.0)
    assert pressures(baro(noise_pa=0.0, bias_pa=50.0), 3) == pytest.approx([truth + 50.0] * 3)
    drifting = pressures(baro(noise_pa=0.0, drift_pa_s=0.5), 77)
    assert drifting[76] - truth == pytest.approx(0.5, abs=1e-9)  # 1 s into the sequence
    assert drifting[0] == pytest.approx(truth, abs=1e-9)
    steps = pressures(baro(3, noise_pa=4.0, resolution_pa=10.0), 500)
    assert all(p % 10.0 == 0.0 for p in steps)
    assert max(abs(p - truth) for p in steps) < 4.0 * 5 + 5.0
    assert len(set(steps)) > 2  # the noise still moves it across steps


def test_rate_on_the_control_grid() -> None:
    b = baro(rate_hz=20.0)
    taken = [j for j in range(3 * 76) if b.step(0.0) is not None]
    assert taken[0] == 0 and len(taken) == 60  # 20 Hz over 3 s of 76 Hz periods
    # sample n at the first period j >= n 76 / 20
    assert taken == [math.ceil(n * 76 / 20 - 1e-9) for n in range(60)]
    assert {b - a for a, b in zip(taken, taken[1:], strict=False)} == {3, 4}
    assert all(due(j, 76.0, 76.0) for j in range(100))


def test_same_seed_same_samples_other_seed_others() -> None:
    a, b, c = pressures(baro(5), 50), pressures(baro(5), 50), pressures(baro(6), 50)
    assert a == b and a != c


def test_hil_sensor_fields() -> None:
    s = baro(noise_pa=0.0).step(10.0)
    assert s is not None
    msg = hil_sensor(123_456, s)
    assert msg.time_usec == 123_456 and msg.id == 0
    assert msg.fields_updated == (1 << 9) | (1 << 11) | (1 << 12)
    assert msg.abs_pressure == pytest.approx(s.pressure_pa / 100.0)
    assert msg.pressure_alt == pytest.approx(atmosphere.altitude_m(msg.abs_pressure * 100.0))
    assert msg.pressure_alt - HOME_ALT_MM / 1000.0 == pytest.approx(10.0, abs=1e-3)
    assert (msg.diff_pressure, msg.xacc, msg.zgyro, msg.zmag) == (0.0, 0.0, 0.0, 0.0)


def command(core: SimCore, armed: bool = True) -> None:
    msg = mavlink.MAVLink_hil_actuator_controls_message(
        core.plant.t_us, [0.57] * 4 + [0.0] * 12, ARMED if armed else 0, 1)
    core.actuator(msg, lockstep=True)


def baro_wire(core: SimCore) -> list[float]:
    """HIL_SENSOR of the current period (sent first, same time as the state), in hPa."""
    wire = core.messages()
    assert wire[0].get_type() == "HIL_SENSOR" and wire[1].get_type() == "HIL_STATE_QUATERNION"
    assert wire[0].time_usec == wire[1].time_usec
    return wire[0].abs_pressure


def test_core_sends_the_hold_sample_then_restarts_at_release() -> None:
    held = SimCore(VEHICLE, ServeConfig(seed=4))
    free = SimCore(VEHICLE, ServeConfig(seed=4, hold=False))
    hold_value = baro_wire(held)
    for _ in range(5):  # held: the same sample, sample 0 of the stream
        command(held, armed=False)
        held.step()
        assert baro_wire(held) == hold_value
    assert baro_wire(free) == hold_value
    command(held)
    held.step()  # released: the stream starts again, as a core that never held
    after_release, fresh = [], []
    for _ in range(30):
        command(free)
        free.step()
        fresh.append(baro_wire(free))
        after_release.append(baro_wire(held))
        command(held)
        held.step()
    # the free core flies the same commands from t=0: its heights equal the released ones
    assert after_release == fresh


def test_no_noise_is_the_truth() -> None:
    core = SimCore(VEHICLE, ServeConfig(noise=False, altitude_m=25.0))
    p_hpa = baro_wire(core)
    assert p_hpa * 100.0 == pytest.approx(true_pressure_pa(25.0), abs=0.01)  # float32 hPa


def test_core_at_20_hz_sends_only_when_due() -> None:
    vehicle = dataclasses.replace(VEHICLE, baro=BaroParams(rate_hz=20.0))
    core = SimCore(vehicle, ServeConfig(hold=False))
    sent = []
    for _ in range(76):
        sent.append(core.sensor() is not None)
        command(core)
        core.step()
    assert sum(sent) == 20 and sent[0]


@pytest.mark.parametrize(("table", "fragment"), [
    ("[baro]\nnoise_pa = -1.0\n", "baro.noise_pa"),
    ("[baro]\nrate_hz = 100.0\n", "above ahrs.rate_hz"),
    ("[baro]\nrate_hz = 0.5\n", "baro.rate_hz"),
    ("[baro]\nbias_pa = nan\n", "baro.bias_pa"),
    ("[baro]\nresolution_pa = 'x'\n", "baro.resolution_pa"),
    ("[baro]\ndrift_pa_s = 5.0\n", "baro.drift_pa_s"),
    ("[baro]\nnoise = 1.0\n", "baro.noise is not a known key"),
    ("baro = 3\n", "baro must be a table"),
])
def test_bad_baro_tables(tmp_path: object, table: str, fragment: str) -> None:
    text = DEFAULT_VEHICLE_FILE.read_text(encoding="utf-8")
    start = text.index("[baro]")
    end = text.index("[simulation]")
    bad = table + text[:start] + text[end:] if not table.startswith("[") else \
        text[:start] + table + "\n" + text[end:]
    path = tmp_path / "v.toml"  # type: ignore[operator]
    path.write_text(bad, encoding="utf-8")
    with pytest.raises(VehicleError, match=fragment):
        load_vehicle(path)


def test_paper_vehicle_baro_is_px4s() -> None:
    assert VEHICLE.baro == BaroParams(rate_hz=76.0, noise_pa=1.0, bias_pa=0.0,
                                      resolution_pa=0.0, drift_pa_s=0.0)
    assert VEHICLE.baro.without_noise() == BaroParams(noise_pa=0.0)
