"""Command line of the vehicle process: ``python -m vehicles`` and ``swarm vehicle``."""

from __future__ import annotations

import argparse
import signal
import sys

from harness.errors import ConfigError
from vehicles.geo import Home
from vehicles.personas import PERSONAS
from vehicles.process import Vehicle, VehicleConfig


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def _home(text: str) -> Home:
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
        return Home(lat, lon, alt)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}: {exc}") from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", type=int, default=0, help="vehicle index N: system id N+1, ports 14580+N / 14540+N")
    p.add_argument("--persona", choices=sorted(PERSONAS), default="px4")
    p.add_argument("--bind", type=_address, help="local HOST:PORT to receive on (default 0.0.0.0:14580+N)")
    p.add_argument("--target", type=_address, help="HOST:PORT to send to (default 127.0.0.1:14540+N)")
    p.add_argument("--home", type=_home, default=Home(), help="LAT,LON,ALT of home (default PX4 SITL's)")
    p.add_argument("--payload", type=float, default=0.0, help="payload mass at start, kg")
    p.add_argument("--tick-hz", type=float, default=50.0, help="autopilot rate")
    p.add_argument("--duration", type=float, help="stop after this many simulated seconds")


def config_from_args(args: argparse.Namespace) -> VehicleConfig:
    kwargs = {"id": args.id, "persona": args.persona, "home": args.home, "payload_kg": args.payload,
              "tick_hz": args.tick_hz}
    if args.bind:
        kwargs["bind_host"], kwargs["bind_port"] = args.bind
    if args.target:
        kwargs["target_host"], kwargs["target_port"] = args.target
    try:
        return VehicleConfig(**kwargs)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args)
        vehicle = Vehicle(config)
    except (ConfigError, OSError) as exc:
        print(f"vehicle: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: vehicle.stop())
    bind, target = vehicle.link.address, config.target
    print(f"vehicle {config.id}: {config.persona} persona, system id {config.system_id}, "
          f"udp {bind[0]}:{bind[1]} -> {target[0]}:{target[1]}", file=sys.stderr, flush=True)
    vehicle.run(duration_s=args.duration)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vehicles", description="One emulated MAVLink vehicle.")
    add_arguments(parser)
    return run(parser.parse_args(argv))
