"""What a ground station sets before a flight: the simulator's options, the gains, the airframe.

- :func:`reset_vehicle`: ``MAV_CMD_BA_SIM_RESET`` to a scenario's initial state.
- :func:`setup_simulator`: ``MAV_CMD_BA_SIM_SETUP`` (61002) with a scenario's seed, noise,
  test stand and rate-gyro range (0: the vehicle's own), for the next reset; one final
  COMMAND_ACK awaited (the autopilot relays the simulator's); a refusal raises
  :class:`FlightError` with the vehicle's reason.
- :func:`set_vehicle_gains`: PARAM_SET of the ``ATT_*`` gains in an order that keeps
  Theorem 1 (``0 < kappa <= min(gamma_max)/2``) and kappa's floor
  (:data:`autopilot.params.KAPPA_MIN_FRACTION`) true after every single set, each echo
  checked, so the autopilot (which refuses any set that breaks them) takes every step.
- :func:`vehicle_file_for`: a scenario file's ``[vehicle]`` overrides merged into a vehicle
  TOML, written for ``--vehicle`` of both children (the airframe of a running vehicle
  cannot change: a new stack is started with it).
"""

from __future__ import annotations

import asyncio
import hashlib
from pathlib import Path
from typing import Any

from airframe.toml_text import toml_document
from autopilot.gain_params import ATT_GAIN_NAMES, GAMMA_MAX, KAPPA, RHO, gains_from
from autopilot.law import Gains
from autopilot.params import KAPPA_MIN_FRACTION
from gcs.client import GcsClient, LinkTimeout
from gcs.param_tool import read_param
from mavlink_dialect import mavlink
from mavlink_dialect.constants import AUTOPILOT_COMPONENT_ID, seed_params
from mavlink_dialect.params_wire import param_name, shortest_float32
from mavlink_dialect.statustext import StatusTextAssembler
from sitl.scenario_files import ScenarioFile
from sitl.scenarios import Scenario

SETUP_TIMEOUT_S = 10.0
"""Longest wait for the setup's one COMMAND_ACK (s): the autopilot gives its answer (or
MAV_RESULT_FAILED) within 5 s of its own time."""
RESET_TIMEOUT_S = 10.0
"""Longest wait for the reset's one COMMAND_ACK (s): the autopilot gives its answer (or
MAV_RESULT_FAILED) within 5 s of its own time."""
PARAM_ECHO_TIMEOUT_S = 2.0


class FlightError(RuntimeError):
    """The flight could not be flown (no vehicle, arming refused, telemetry stopped)."""


class VehicleRefused(FlightError):
    """The vehicle answered and said no (a command's ACK, a parameter kept).

    It is in a known state: a persistent stack may fly again.
    """


def setup_params(scenario: Scenario, *, seed: int, noise: bool) -> tuple[float, ...]:
    """``MAV_CMD_BA_SIM_SETUP`` params of ``scenario`` flown with ``seed`` and ``noise``."""
    rates = scenario.rate_range_deg_s or (0.0, 0.0, 0.0)
    return (*seed_params(seed), 1.0 if noise else 0.0, 1.0 if scenario.test_stand else 0.0,
            *(float(r) for r in rates))


async def vehicle_command(client: GcsClient, command: int, params: tuple[float, ...], *,
                          what: str, timeout_s: float) -> None:
    """One of our simulator commands through the autopilot; returns once ACCEPTED.

    A refusal raises :class:`FlightError` with the result and the reason the vehicle gave
    (its last STATUSTEXT naming ``what``).
    """
    texts: list[str] = []
    assembler = StatusTextAssembler()

    def keep(msg: Any) -> None:
        got = assembler.add(msg)
        if got is not None:
            texts.append(got[1])

    undo = client.subscribe("STATUSTEXT", keep)
    name = mavlink.enums["MAV_CMD"][command].name
    try:
        result = await client.command_long(command, params, timeout_s=timeout_s, retries=1)
    except LinkTimeout:
        raise FlightError(f"no answer to the {what} ({name}) within {timeout_s:g} s"
                          f"{client.silence_hint()}") from None
    finally:
        undo()
    if result != mavlink.MAV_RESULT_ACCEPTED:
        entry = mavlink.enums["MAV_RESULT"].get(result)
        why = [t for t in texts if what in t]
        raise VehicleRefused(f"the vehicle refused the {what} ({name}: COMMAND_ACK "
                          f"{entry.name if entry else result})" + (f": {why[-1]}" if why else ""))


async def setup_simulator(client: GcsClient, scenario: Scenario, *, seed: int,
                          noise: bool) -> None:
    """``MAV_CMD_BA_SIM_SETUP`` of ``scenario``: in force from the next reset."""
    await vehicle_command(client, mavlink.MAV_CMD_BA_SIM_SETUP,
                          setup_params(scenario, seed=seed, noise=noise), what="setup",
                          timeout_s=SETUP_TIMEOUT_S)


def reset_params(scenario: Scenario) -> tuple[float, ...]:
    """``MAV_CMD_BA_SIM_RESET`` params of ``scenario``'s start (deg, deg/s, m)."""
    return (*scenario.init_euler_deg, *scenario.init_rates_deg_s, scenario.altitude_m)


async def reset_vehicle(client: GcsClient, scenario: Scenario) -> None:
    """Reset the simulated vehicle to ``scenario``'s initial state; returns once ACCEPTED.

    The autopilot disarms, returns to STABILIZED and forwards the reset to the simulator;
    its one COMMAND_ACK comes once samples of the new state arrive.  A refusal raises
    :class:`FlightError` with the result and the reason the vehicle gave (STATUSTEXT).
    """
    await vehicle_command(client, mavlink.MAV_CMD_BA_SIM_RESET, reset_params(scenario),
                          what="reset", timeout_s=RESET_TIMEOUT_S)


async def set_param(client: GcsClient, name: str, value: float) -> None:
    """PARAM_SET of a REAL32 parameter, checked against the PARAM_VALUE echo."""
    waiter = asyncio.create_task(client.wait_message(
        "PARAM_VALUE", PARAM_ECHO_TIMEOUT_S, lambda m: param_name(m) == name))
    await asyncio.sleep(0)
    client.send(mavlink.MAVLink_param_set_message(client.target_system, AUTOPILOT_COMPONENT_ID,
                                                  name.encode(), value,
                                                  mavlink.MAV_PARAM_TYPE_REAL32))
    try:
        echo = await waiter
    except LinkTimeout:
        raise FlightError(f"no PARAM_VALUE echo of {name} within "
                          f"{PARAM_ECHO_TIMEOUT_S:g} s") from None
    if abs(echo.param_value - value) > 1e-6 * max(1.0, abs(value)):
        raise VehicleRefused(f"the autopilot refused {name} = {value:g} (it kept "
                          f"{shortest_float32(echo.param_value):g})")


async def vehicle_gains(client: GcsClient) -> Gains:
    """The gains the vehicle flies: its ATT_* parameters (PARAM_REQUEST_READ)."""
    values = {name: shortest_float32(float((await read_param(client, name)).value))
              for name in ATT_GAIN_NAMES}  # 0.075 as set, not its float32 0.07500000298
    return gains_from(values)


def gain_steps(current: Gains, target: Gains) -> list[tuple[str, float]]:
    """``(name, value)`` sets from ``current`` to ``target``, each leaving valid gains.

    The rates first (Theorem 1 does not involve them); then kappa to a value valid for
    every mix of the old and new torque bounds, the bounds one by one, and kappa to its
    target.  Values already in force are not sent.  Raises :class:`FlightError` when the
    bounds change by more than kappa's floor allows in one go (a ratio of 1/floor).
    """
    steps = [(n, v) for n, v, old in zip(RHO, target.rho_rad_s, current.rho_rad_s,
                                         strict=True) if v != old]
    g0, g1 = current.gamma_max_nm, target.gamma_max_nm
    lowest = min(min(g0), min(g1))  # the smallest min(gamma_max) of any mix
    highest = min(max(a, b) for a, b in zip(g0, g1, strict=True))  # the largest
    kappa = current.kappa
    if g0 != g1:
        low, high = KAPPA_MIN_FRACTION * highest / 2.0, lowest / 2.0
        if low > high:
            raise FlightError(f"cannot change ATT_GMAX_* from {list(g0)} to {list(g1)} in "
                              "steps that keep kappa within Theorem 1 and its floor: set "
                              "them by hand (gcs param set) in smaller steps")
        mid = next((k for k in (kappa, target.kappa) if low <= k <= high), high)
        if mid != kappa:
            steps.append((KAPPA, mid))
            kappa = mid
        steps += [(n, v) for n, v, old in zip(GAMMA_MAX, g1, g0, strict=True) if v != old]
    if target.kappa != kappa:
        steps.append((KAPPA, target.kappa))
    return steps


async def set_vehicle_gains(client: GcsClient, gains: Gains) -> None:
    """Give the vehicle ``gains`` by PARAM_SET, Theorem 1 true at every step (:func:`gain_steps`).

    The current gains are read first (PARAM_REQUEST_READ); each set's echo is checked
    (:class:`FlightError` when refused).
    """
    current = await vehicle_gains(client)
    for name, value in gain_steps(current, gains):
        await set_param(client, name, value)


def vehicle_file_for(spec: ScenarioFile, base_file: str | Path | None,
                     directory: str | Path) -> Path:
    """The vehicle TOML of ``base_file`` (default the paper's) with ``spec``'s overrides.

    Checked as a vehicle file (:meth:`sitl.scenario_files.ScenarioFile.vehicle` raises
    :class:`~sitl.scenario_files.ScenarioFileError` naming the key), written in
    ``directory`` under a name hashing its content (the same overrides: the same file),
    for ``--vehicle`` of the simulator and the autopilot.
    """
    spec.vehicle(base_file)  # the file's rules, before anything is written
    text = toml_document(spec.vehicle_data(base_file))  # tables inline: the same data
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"vehicle-{hashlib.sha256(text.encode()).hexdigest()[:16]}.toml"
    if not path.exists():
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    return path
