"""What ``gcs fly SCENARIO|FILE`` flies: the scenario file and the command line, reconciled.

A built-in name flies its shipped file (:func:`sitl.scenario_files.resolve_scenario`).
The file gives the scenario, model, seed, noise, gains, vehicle overrides and ``[expect]``;
an option given on the command line wins, as in ``sitl simulate FILE``.  Over MAVLink:

- the law is the autopilot's, eq. (26)/(28): a file's other law (or ``--law``,
  ``--no-sign-selection``) is refused (exit 2, one line);
- the model: ``quadrotor``, or ``rigid-body`` served by ``sitl serve --model rigid-body``
  (a stack this command starts; with ``--connect`` the running stack's model is flown);
- gains: a stack started with them (``--kappa ...`` of the autopilot); with ``--connect``
  the file's or the command line's are set by PARAM_SET
  (:func:`gcs.flight_setup.set_vehicle_gains`), else the vehicle flies its own ``ATT_*``;
- vehicle overrides: both children started with the merged vehicle file
  (:func:`gcs.flight_setup.vehicle_file_for`); with ``--connect`` refused (the airframe of a
  running vehicle cannot change);
- ``[expect]`` is judged (:func:`sitl.expectations.judge`) unless an option changes the
  flight it was written for (:data:`UNJUDGED`).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from airframe.vehicle import Vehicle
from autopilot.law import Gains
from mavlink_dialect.cliargs import UsageError
from sitl.cli import with_overrides
from sitl.expectations import Verdict, judge, passed
from sitl.plant import Model
from sitl.scenario_files import ScenarioFile, resolve_scenario, scenario_gains
from sitl.scenarios import Scenario
from sitl.simulation import Trajectory

UNJUDGED = (("duration", "--duration"), ("init_euler_deg", "--init-euler-deg"),
            ("init_rates_deg_s", "--init-rates-deg-s"))
"""Options that change the flight, so that a file's ``[expect]`` is not judged (as
``sitl simulate``)."""
SEED_LIMIT = 2**48
"""Seeds sent by MAV_CMD_BA_SIM_SETUP are below this (two 24-bit halves)."""


@dataclass(frozen=True, slots=True)
class FlyPlan:
    """One ``gcs fly`` flight, every choice made."""

    spec: ScenarioFile
    scenario: Scenario
    model: Model
    gains: Gains
    gains_given: bool
    """The file or the command line names gains (with ``--connect``: set by PARAM_SET)."""
    seed: int
    noise: bool
    vehicle: Vehicle
    unjudged: str | None
    """Why ``[expect]`` is not judged (an option changed the flight), else None."""


def plan_flight(args: argparse.Namespace) -> FlyPlan:
    """The flight ``args`` ask for; :class:`~mavlink_dialect.cliargs.UsageError` if it cannot be."""
    if args.law not in (None, "bounded") or args.no_sign_selection:
        raise UsageError("gcs fly runs the autopilot's law, eq. (26)/(28): no --law or "
                         "--no-sign-selection")
    spec = resolve_scenario(args.scenario)
    if (spec.law or "bounded") != "bounded":
        raise UsageError(f"{spec.path}: law: gcs fly flies the autopilot's bounded law "
                         f"(26)/(28); {spec.law!r} flies in process only (sitl simulate)")
    model = Model(args.model or spec.model or Model.QUADROTOR.value)
    scenario = with_overrides(spec.scenario, args)
    if scenario.test_stand and model is not Model.QUADROTOR:
        raise UsageError(f"{spec.path}: test_stand: locks the quadrotor's translation; the "
                         "rigid body has none (give one of test_stand, --model rigid-body)")
    if args.connect and spec.vehicle_overrides:
        raise UsageError(f"{spec.path}: vehicle: --connect flies a running vehicle, whose "
                         "airframe cannot change: fly it without --connect (a stack started "
                         "with the merged vehicle file)")
    seed = args.seed if args.seed is not None else (spec.seed or 0)
    if args.connect and not 0 <= seed < SEED_LIMIT:
        raise UsageError(f"--seed: with --connect a seed is sent in two 24-bit halves "
                         f"(MAV_CMD_BA_SIM_SETUP): 0 <= seed < 2**48, got {seed}")
    noise = not args.no_noise and (spec.noise if spec.noise is not None else True)
    gains = scenario_gains(spec.gains, args.kappa, args.rho, args.gamma_max)
    given = bool(spec.gains) or any(v is not None for v in (args.kappa, args.rho,
                                                            args.gamma_max))
    changed = [flag for name, flag in UNJUDGED if getattr(args, name, None) is not None]
    unjudged = f"{', '.join(changed)} changed the flight the file's [expect] was written " \
        "for" if changed and not spec.expect.is_empty else None
    return FlyPlan(spec, scenario, model, gains, given, seed, noise,
                   spec.vehicle(args.vehicle), unjudged)


def judge_flight(plan: FlyPlan, traj: Trajectory, summary: dict) -> list[Verdict]:
    """Judge ``[expect]`` into ``summary`` (``expectations``, ``passed``); the failures."""
    if plan.spec.expect.is_empty:
        return []
    if plan.unjudged is not None:
        summary["expectations_skipped"] = plan.unjudged
        return []
    verdicts = judge(traj, plan.spec.expect)
    summary["expectations"] = [v.as_dict() for v in verdicts]
    summary["passed"] = passed(verdicts)
    return [v for v in verdicts if not v.passed]
