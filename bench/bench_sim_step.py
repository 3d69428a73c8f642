"""The simulator's lockstep step in process: microseconds per step, split by phase.

What ``sitl serve --lockstep`` does per period without the socket: parse the autopilot's
``HIL_ACTUATOR_CONTROLS`` frame (``fastcodec.StreamParser``, as ``TcpLink``), take it
(``SimCore.actuator``), advance the period (``SimCore.step``: plant, AHRS, barometer, the
next sample's messages) and frame the write (events, rotor report, sample) as the server
does (``Link.encode_all``).  The vehicle flies armed at a hover-ish command with noise on,
as the paper's runs.

    .venv/bin/python bench/bench_sim_step.py [--steps N] [--repeats R] [--profile]

Prints the best of ``R`` chunks of ``N`` steps (us per step) for the whole step and each
phase; ``--profile`` adds a cProfile of one chunk, sorted by own time.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from airframe.vehicle import load_vehicle  # noqa: E402
from mavlink_dialect import fastcodec  # noqa: E402
from mavlink_dialect import mavlink as M  # noqa: E402
from mavlink_dialect.constants import SIM_COMPONENT_ID  # noqa: E402
from mavlink_dialect.links import Link, encode_frame, make_codec  # noqa: E402
from sitl.sim_core import ServeConfig, SimCore  # noqa: E402

VEHICLE = load_vehicle()


def _command_frame(autopilot: object, t_us: int, k: int) -> bytes:
    u = VEHICLE.geometry.hover_speed_rad_s(VEHICLE.hover_thrust_n) \
        / VEHICLE.geometry.max_speed_rad_s
    d = 0.02 * math.sin(0.05 * k)
    msg = M.MAVLink_hil_actuator_controls_message(
        t_us, [u + d, u - d, u + 0.5 * d, u - 0.5 * d] + [0.0] * 12,
        M.MAV_MODE_FLAG_SAFETY_ARMED, 1)
    return encode_frame(autopilot, msg)


def _wire(core: SimCore) -> tuple[object, ...]:
    """What the server sends: ``SimCore.wire`` (its messages on a tree before it existed)."""
    wire = getattr(core, "wire", None)
    return wire() if wire is not None else core.messages()


def _rotors(core: SimCore) -> tuple[object, ...]:
    """The rotor report as the server sends it: ``SimCore.rotor_wire``.

    A tree from before it (run with this file) has ``rotor_report`` instead.
    """
    rotor_wire = getattr(core, "rotor_wire", None)
    return rotor_wire() if rotor_wire is not None else core.rotor_report()  # type: ignore[attr-defined]


def _framer() -> Callable[[tuple[object, ...]], bytes]:
    """The server's framing of one write: ``Link.encode_all`` of its link.

    On older trees ``fastcodec.frame_all`` of the link's codec, or its ``encode`` of each.
    """
    link = Link("bench", 1, SIM_COMPONENT_ID)
    encode_all = getattr(link, "encode_all", None)
    if encode_all is not None:
        return encode_all
    frame_all = getattr(fastcodec, "frame_all", None)
    if frame_all is not None:
        return lambda msgs: frame_all(link.codec, msgs)
    return lambda msgs: b"".join(link.encode(m) for m in msgs)


def chunk(core: SimCore, n: int, frames: list[bytes]) -> dict[str, float]:
    """``n`` lockstep steps of ``core``; seconds spent per phase."""
    parser = fastcodec.StreamParser(make_codec(1, SIM_COMPONENT_ID))
    frame = _framer()
    clock = time.perf_counter
    spent = dict.fromkeys(("parse", "actuator", "step", "encode"), 0.0)
    t_total = clock()
    for i in range(n):
        t0 = clock()
        (msg,) = parser.parse(frames[i])
        t1 = clock()
        core.actuator(msg, lockstep=True)
        t2 = clock()
        events = core.step()
        t3 = clock()
        sent = (*events, *_rotors(core), *_wire(core))
        out = frame(sent)
        t4 = clock()
        spent["parse"] += t1 - t0
        spent["actuator"] += t2 - t1
        spent["step"] += t3 - t2
        spent["encode"] += t4 - t3
        assert out
    spent["total"] = clock() - t_total
    return spent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--profile", action="store_true")
    args = parser.parse_args()
    autopilot = make_codec(1, 1)
    best: dict[str, float] = {}
    for r in range(args.repeats + args.profile):
        core = SimCore(VEHICLE, ServeConfig(seed=r, hold=False))
        probe = SimCore(VEHICLE, ServeConfig(seed=r, hold=False))
        frames = []  # the commands answering the samples of periods 0 .. n-1
        for k in range(args.steps):
            frames.append(_command_frame(autopilot, probe.plant.t_us, k))
            probe.plant.k += 1
        if r == args.repeats:
            prof = cProfile.Profile()
            prof.enable()
            chunk(core, args.steps, frames)
            prof.disable()
            pstats.Stats(prof).sort_stats("tottime").print_stats(25)
            continue
        spent = chunk(core, args.steps, frames)
        for key, s in spent.items():
            best[key] = min(best.get(key, math.inf), s / args.steps * 1e6)
    print(f"sitl lockstep step in process, best of {args.repeats} x {args.steps} steps "
          f"(us per step): " + ", ".join(f"{k} {v:.1f}" for k, v in best.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
