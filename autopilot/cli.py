"""Command line of the autopilot process: ``python -m autopilot [options]``."""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from airframe.vehicle import VehicleError, load_vehicle
from autopilot.app import Autopilot, AutopilotConfig
from autopilot.gain_params import add_gain_options, paper_gains_with
from autopilot.law import GainError
from autopilot.params import ParamStore
from autopilot.zenoh_link import add_autopilot_options, describe_links, links_from_args
from mavlink_dialect.cliargs import (
    CliParser,
    port_arg,
    system_id_arg,
)
from mavlink_dialect.event_loop import run
from mavlink_dialect.links import parse_endpoint
from mavlink_dialect.shm_segment import shm_name
from mavlink_dialect.signing import KeyFile


def build_parser() -> argparse.ArgumentParser:
    """Parser of ``python -m autopilot``."""
    p = CliParser(prog="autopilot", description="Bounded attitude autopilot (MAVLink).")
    p.add_argument("--sim", default="tcp:127.0.0.1:4560",
                   help="simulator endpoint: tcp:HOST:PORT (default tcp:127.0.0.1:4560), or "
                   "shm:NAME for sitl serve --shm NAME (shared memory, same frames)")
    p.add_argument("--lockstep", action="store_true",
                   help="run on the simulator's time (the simulator must run --lockstep)")
    p.add_argument("--host", default="127.0.0.1", help="address the UDP links bind and send to")
    p.add_argument("--gcs-port", type=port_arg, default=14550, help="GCS remote UDP port (14550)")
    p.add_argument("--gcs-local-port", type=port_arg, default=18570,
                   help="local UDP port of the GCS link (18570; 0 = any)")
    p.add_argument("--api-port", type=port_arg, default=14540,
                   help="offboard API remote UDP port (14540)")
    p.add_argument("--api-local-port", type=port_arg, default=14580,
                   help="local UDP port of the API link (14580; 0 = any)")
    p.add_argument("--system-id", type=system_id_arg, default=None, metavar="1..255",
                   help="MAVLink system id (default: MAV_SYS_ID of --params, else 1)")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: the paper's)")
    add_gain_options(p)
    p.add_argument("--params", metavar="FILE",
                   help="parameter file: loaded at start, saved on every change")
    p.add_argument("--log-dir", metavar="DIR", default="logs",
                   help="where the flight's .tlog is written (default ./logs)")
    p.add_argument("--no-log", action="store_true", help="do not write a flight log")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing: the key file (created, mode 0600, by SETUP_SIGNING "
                   "if missing); with a key every frame is signed and unsigned ones dropped")
    p.add_argument("--log-level", default="WARNING",
                   choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                   help="least severe log messages shown on stderr (default WARNING)")
    add_autopilot_options(p)
    return p


def config_from_args(args: argparse.Namespace) -> AutopilotConfig:
    """Validated configuration; raises ValueError subclasses with readable messages."""
    shm = sim_shm(args)
    if shm is not None:
        sim = ("127.0.0.1", 4560)  # unused: the link is the shared memory's
    else:
        scheme, sim = parse_endpoint(args.sim)
        if scheme != "tcp":
            raise ValueError(f"--sim must be a tcp: or shm: endpoint, got {args.sim!r}")
    gains = paper_gains_with(args.kappa, args.rho, args.gamma_max)
    vehicle = load_vehicle(args.vehicle)
    ParamStore.for_airframe(vehicle, gains=gains)  # the table's ranges (ValueError)
    host = args.host
    return AutopilotConfig(
        vehicle=vehicle, gains=gains, system_id=args.system_id,
        sim=sim, sim_shm=shm, lockstep=args.lockstep,
        gcs_local=(host, args.gcs_local_port),
        gcs_remote=None if args.no_gcs_remote else (host, args.gcs_port),
        api_local=(host, args.api_local_port),
        api_remote=None if args.no_api_remote else (host, args.api_port),
        params_file=Path(args.params) if args.params else None,
        log_dir=None if args.no_log else Path(args.log_dir),
        extra_links=links_from_args(args),
        signing=KeyFile.load(args.signing_key) if args.signing_key else None,
    )


def sim_shm(args: argparse.Namespace) -> str | None:
    """The segment NAME of ``--sim shm:NAME`` (ValueError when bad), None for TCP."""
    if not args.sim.startswith("shm:"):
        return None
    try:
        return shm_name(args.sim.removeprefix("shm:"))
    except ValueError as exc:
        raise ValueError(f"--sim: {exc}") from None


def _port(remote: tuple[str, int] | None) -> str:
    """The remote port of a UDP link for the start-up line ("none": no default remote)."""
    return "none" if remote is None else str(remote[1])


def _signing(config: AutopilotConfig) -> str:
    """The signing part of the start-up line (empty without ``--signing-key``)."""
    if config.signing is None:
        return ""
    return f", signing {'on' if config.signing.key else 'off (no key yet)'}"


async def _serve(config: AutopilotConfig) -> None:
    autopilot = Autopilot(config)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, autopilot.request_stop)
    try:  # stop() closes what start() opened, also after a start-up error (a Zenoh session)
        await autopilot.start()
        gcs, api = autopilot.gcs_links[:2]
        print(f"autopilot: system {config.system_id}, sim {autopilot.sim.where}"
              f"{' (lockstep)' if config.lockstep else ''}, gcs udp {gcs.local[0]}:"
              f"{gcs.local[1]} -> {_port(config.gcs_remote)}, api udp {api.local[0]}:"
              f"{api.local[1]} -> {_port(config.api_remote)}{describe_links(autopilot)}"
              f"{_signing(config)}",
              flush=True)
        await autopilot.wait_stopped()
    finally:
        await autopilot.stop()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="autopilot %(levelname)s: %(message)s")
    try:
        config = config_from_args(args)
    except (GainError, VehicleError, ValueError) as exc:
        print(f"autopilot: error: {exc}", file=sys.stderr)
        return 2
    try:
        run(_serve(config))
    except OSError as exc:
        print(f"autopilot: error: {exc}", file=sys.stderr)
        return 1
    return 0
