"""The vertical controller in closed loop, in process (run by hand).

``.venv/bin/python bench/bench_altitude.py [--plot /tmp/brief/height_step.png]``

The autopilot's own core (:class:`autopilot.core.FlightCore`: estimator, ALTCTL, the
vertical controller, the law) flies the simulator's quadrotor (:class:`sitl.plant.Plant`)
with the simulator's barometer (:mod:`sitl.baro`, the vehicle TOML's noise), one control
period at a time, as a lockstep stack does without the sockets.  Prints:

- ALTCTL step: hover at 10 m, throttle stick full up for 3 s, then centred: the climb rate
  (mean over the last 1.5 s of the stick, against ``MPC_Z_VEL_MAX_UP``), the 10-90 % rise
  time of the height change, the overshoot above the held height, and the hold error (RMS
  and max of the true height about its mean, 2 s to 32 s after centring);
- the same hold with a coarse baro (10 Pa noise, 10 Pa quantisation);
- OFFBOARD, roll 15 deg with the thrust-ignore bit: the largest height change in 20 s.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable

import numpy as np

from airframe.vehicle import BaroParams, Vehicle, load_vehicle
from autopilot import quaternion as quat
from autopilot.clock import SampleClock
from autopilot.core import FlightCore
from autopilot.manual import Sticks
from autopilot.modes import FlightMode
from autopilot.params import ParamStore
from autopilot.state import Sample
from autopilot.target import AttitudeTarget
from sitl.baro import Baro
from sitl.plant import Plant

CENTRED = Sticks(0.0, 0.0, 0.5, 0.0)
FULL_UP = Sticks(0.0, 0.0, 1.0, 0.0)


def fly(vehicle: Vehicle, baro: BaroParams, seconds: float, mode: FlightMode,
        sticks: Callable[[float], Sticks | None], *, seed: int = 1,
        target: AttitudeTarget | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fly ``seconds`` from a hover at 10 m; returns time (s), true height, estimate (m)."""
    plant = Plant(vehicle, altitude_m=10.0, seed=seed)
    sensor = Baro(baro, np.random.default_rng([seed, 1]), 1.0 / vehicle.control_period_s)
    clock = SampleClock()
    params = ParamStore.for_airframe(vehicle)
    core = FlightCore(vehicle, params, clock, system_id=1, component_id=1, lockstep=True)
    st = core.state
    t, h_true, h_est = [], [], []
    n = round(seconds / vehicle.control_period_s)
    for k in range(n):
        t_us = plant.t_us
        clock.set_us(t_us)
        height = -plant.position_m[2]
        b = sensor.step(height)
        if b is not None:
            st.baro_height_m = b.pressure_alt_m - 488.0
        s = plant.sample()
        st.sample = Sample(tuple(s.q), tuple(s.omega_rad_s), t_us, t_us)
        st.sim_connected = True
        if k == 0:  # armed from the start (the simulator holds the vehicle until then)
            if target is not None:
                st.target, st.last_setpoint_us, st.thrust_ignore = target, t_us, True
            assert core.modes.request(mode, t_us, st.last_setpoint_us, st.sample.q,
                                      height_valid=True).accepted
            st.armed = True
        if target is not None:
            st.last_setpoint_us = t_us
        stick = sticks(plant.t_s)
        if stick is not None:
            st.sticks, st.sticks_us = stick, t_us
        core.step()
        plant.advance(vehicle.geometry.speeds_from_commands(st.commands))
        plant.apply_ground()
        t.append(plant.t_s)
        h_true.append(-plant.position_m[2])
        h_est.append(st.height.height_m)
    return np.array(t), np.array(h_true), np.array(h_est)


def step_response(vehicle: Vehicle, baro: BaroParams) -> dict[str, float]:
    """ALTCTL: 2 s centred, 3 s full up, 33 s centred; the figures of the step."""
    t_up, t_centre = 2.0, 5.0
    up = vehicle_param(vehicle, "MPC_Z_VEL_MAX_UP")

    def sticks(ts: float) -> Sticks:
        return FULL_UP if t_up <= ts < t_centre else CENTRED

    t, h, est = fly(vehicle, baro, 38.0, FlightMode.ALTCTL, sticks)
    climb_win = (t >= t_centre - 1.5) & (t < t_centre)
    climb = float(np.polyfit(t[climb_win], h[climb_win], 1)[0])
    hold = (t >= t_centre + 2.0) & (t <= t_centre + 32.0)
    ref = float(h[hold].mean())
    h0 = float(h[t < t_up].mean())
    rise = ref - h0
    t10 = float(t[np.argmax(h >= h0 + 0.1 * rise)])
    t90 = float(t[np.argmax(h >= h0 + 0.9 * rise)])
    return {"climb_m_s": climb, "climb_expected_m_s": up, "rise_m": rise,
            "rise_10_90_s": t90 - t10, "overshoot_m": float(h[t >= t_centre].max()) - ref,
            "hold_rms_m": float(np.sqrt(np.mean((h[hold] - ref) ** 2))),
            "hold_max_m": float(np.abs(h[hold] - ref).max()),
            "estimate_rms_error_m": float(np.sqrt(np.mean((est[hold] - h[hold]) ** 2))),
            "_t": t, "_h": h, "_est": est}  # type: ignore[dict-item]


def vehicle_param(vehicle: Vehicle, name: str) -> float:
    return float(ParamStore.for_airframe(vehicle).value(name))


def tilted_hold(vehicle: Vehicle, baro: BaroParams) -> float:
    """OFFBOARD, roll 15 deg, thrust-ignore: the largest height change (m) in 20 s."""
    q = quat.from_euler_deg((15.0, 0.0, 0.0))
    t, h, _ = fly(vehicle, baro, 20.0, FlightMode.OFFBOARD, lambda ts: None,
                  target=AttitudeTarget(q=q, thrust=0.58))
    return float(np.abs(h - h[0]).max())


def stick_loss(vehicle: Vehicle, baro: BaroParams) -> float:
    """ALTCTL, roll stick half right for 3 s, then no sticks: the largest height change (m).

    From the last stick to 4 s after it (the height is held 5 s before the descent).
    """
    half_right = Sticks(0.0, 0.5, 0.5, 0.0)
    t, h, _ = fly(vehicle, baro, 8.0, FlightMode.ALTCTL,
                  lambda ts: half_right if ts < 3.0 else None)
    window = (t >= 3.0) & (t <= 7.0)
    h_last = h[np.argmax(t >= 3.0)]
    return float(np.abs(h[window] - h_last).max())


def main() -> None:
    """Run the flights and print one line each."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--plot", help="PNG of the step response")
    args = parser.parse_args()
    vehicle = load_vehicle()
    results = {}
    for name, baro in (("baro " + _describe(vehicle.baro), vehicle.baro),
                       ("baro 10 Pa noise, 10 Pa step",
                        dataclasses.replace(vehicle.baro, noise_pa=10.0, resolution_pa=10.0))):
        r = step_response(vehicle, baro)
        results[name] = r
        print(f"ALTCTL step ({name}): climb {r['climb_m_s']:.2f} m/s (MPC_Z_VEL_MAX_UP "
              f"{r['climb_expected_m_s']:g}), rise {r['rise_m']:.2f} m, 10-90 % "
              f"{r['rise_10_90_s']:.2f} s, overshoot {r['overshoot_m']:.3f} m, hold RMS "
              f"{r['hold_rms_m']:.3f} m max {r['hold_max_m']:.3f} m (30 s), estimate RMS "
              f"error {r['estimate_rms_error_m']:.3f} m")
    loss_dev = stick_loss(vehicle, vehicle.baro)
    print(f"ALTCTL roll stick 0.5 for 3 s, then lost: height change {loss_dev:.3f} m max "
          "over the 4 s after the last stick")
    dev = tilted_hold(vehicle, vehicle.baro)
    print(f"OFFBOARD roll 15 deg, thrust ignored: height change {dev:.3f} m max in 20 s")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(9, 4.5))
        for name, r in results.items():
            ax.plot(r["_t"], r["_h"], label=f"true height, {name}")
        r = next(iter(results.values()))
        ax.plot(r["_t"], r["_est"], lw=0.6, label="estimate (first)")
        ax.axvspan(2.0, 5.0, color="0.9", label="stick full up")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("height above ground (m)")
        ax.set_title("ALTCTL: throttle stick full up for 3 s, then centred")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"plot: {args.plot}")


def _describe(b: BaroParams) -> str:
    return f"{b.noise_pa:g} Pa noise at {b.rate_hz:g} Hz" + (
        f", {b.resolution_pa:g} Pa step" if b.resolution_pa else "")


if __name__ == "__main__":
    main()
