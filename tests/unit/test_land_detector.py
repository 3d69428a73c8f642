"""The land detector (:mod:`autopilot.land_detector`): EXTENDED_SYS_STATE's landed state."""

from __future__ import annotations

from autopilot.land_detector import (
    IN_AIR,
    LANDING,
    ON_GROUND,
    TAKEOFF,
    TAKEOFF_TIMEOUT_S,
    TRIGGER_S,
    UNDEFINED,
    LandDetector,
)

DT_US = 13_158
HOVER, THR_MIN = 0.58, 0.12


def run(det: LandDetector, seconds: float, t0_us: int = 0, *, valid: bool = True,
        armed: bool = False, thrust: float = 0.0, h: float = 0.0, climb: float = 0.0,
        landing: bool = False, h_rate: float = 0.0) -> tuple[LandDetector, list[int], int]:
    states, t = [], t0_us
    for _ in range(round(seconds * 1e6 / DT_US)):
        t += DT_US
        h += h_rate * DT_US * 1e-6
        det = det.update(t, valid=valid, armed=armed, thrust=thrust, height_m=h,
                         climb_m_s=climb, thr_min=THR_MIN, hover_thrust=HOVER, landing=landing)
        states.append(det.state)
    return det, states, t


def test_no_height_estimate_is_undefined() -> None:
    det, states, _ = run(LandDetector(), 3.0, valid=False)
    assert set(states) == {UNDEFINED}


def test_disarmed_and_still_is_on_the_ground_after_the_trigger_time() -> None:
    det, states, t = run(LandDetector(), TRIGGER_S - 0.05)
    assert ON_GROUND not in states
    det, states, _ = run(det, 0.1, t)
    assert states[-1] == ON_GROUND


def test_takeoff_then_in_air_one_metre_up() -> None:
    det, _, t = run(LandDetector(), 1.5)
    assert det.state == ON_GROUND
    det, states, t = run(det, 0.3, t, armed=True, thrust=0.7, climb=1.0, h_rate=1.0)
    assert states[-1] == TAKEOFF
    det, states, t = run(det, 1.0, t, armed=True, thrust=0.7, climb=1.0, h=0.3, h_rate=1.0)
    assert states[-1] == IN_AIR


def test_released_in_the_air_becomes_in_air_without_climbing() -> None:
    # SITL holds the vehicle (disarmed, still: on the ground for PX4 too) until armed.
    det, _, t = run(LandDetector(), 2.0, h=10.0)
    assert det.state == ON_GROUND
    det, states, t = run(det, TAKEOFF_TIMEOUT_S + 0.1, t, armed=True, thrust=HOVER, h=10.0)
    assert states[0] == TAKEOFF and states[-1] == IN_AIR


def test_landing_while_descending_then_on_the_ground_at_low_thrust() -> None:
    det, _, t = run(LandDetector(), 0.5, armed=True, thrust=HOVER, h=10.0, climb=-0.7)
    assert det.state == IN_AIR
    det, states, t = run(det, 1.0, t, armed=True, thrust=0.5, h=10.0, climb=-0.7,
                         landing=True)
    assert set(states) == {LANDING}
    det, states, t = run(det, TRIGGER_S + 0.1, t, armed=True, thrust=THR_MIN, h=0.0,
                         landing=True)
    assert states[-1] == ON_GROUND


def test_hovering_armed_is_never_on_the_ground() -> None:
    det, states, _ = run(LandDetector(state=IN_AIR), 5.0, armed=True, thrust=HOVER, h=5.0)
    assert set(states) == {IN_AIR}
