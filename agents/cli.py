"""Command line of the agent process: ``python -m agents --id N ...``."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from agents import policies
from contracts.errors import ConfigError, HarnessError
from vehicles.cli import _address, _home, one_blas_thread, parse_args
from vehicles.geo import Home

if TYPE_CHECKING:
    from agents.process import AgentConfig


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m agents", description="The companion computer of vehicle N.")
    p.add_argument("--id", type=int, default=0, help="vehicle index N (system id N+1)")
    p.add_argument("--bus", required=True, metavar="ENDPOINT", help="the run's Zenoh router, tcp/HOST:PORT")
    p.add_argument("--run", default="run", help="the run's key prefix swarm/RUN/ (default: run)")
    p.add_argument("--bind", type=_address, help="HOST:PORT the telemetry arrives on (default 127.0.0.1:14540+N)")
    p.add_argument("--vehicle", type=_address, help="the vehicle's HOST:PORT (default 127.0.0.1:14580+N)")
    p.add_argument("--origin", type=_home, default=Home(), help="LAT,LON,ALT of the scenario frame's origin")
    p.add_argument("--altitude", type=float, default=10.0, help="flight height above home, m")
    p.add_argument("--policy", default=policies.DEFAULT,
                   help=f"builtin:NAME, bundled:NAME or a policy file (default {policies.DEFAULT})")
    p.add_argument("--max-speed", type=float, default=1.0, help="m/s")
    p.add_argument("--observation-range", type=float, default=50.0, help="m")
    p.add_argument("--neighbours", type=int, default=2, help="k nearest neighbours observed")
    p.add_argument("--decision-hz", type=float, default=10.0)
    p.add_argument("--realtime", action="store_true", help="wall clock instead of the harness's lockstep ticks")
    p.add_argument("--epoch-ns", type=int, default=0, help="with --realtime: the run's t = 0 as Unix ns")
    p.add_argument("--exit-with-parent", action="store_true", help="get SIGTERM when the parent process dies")
    p.add_argument("--group", type=Path, metavar="FILE",
                   help="serve several agents in this process (lockstep): FILE is a JSON list of per-agent "
                        "argument lists (--id, --bind, --vehicle, ...); --bus and --run come from here")
    return p


def config_from_args(args: argparse.Namespace) -> AgentConfig:
    from agents.process import AgentConfig

    return AgentConfig(
        id=args.id, bus=args.bus, run=args.run, bind=args.bind or ("127.0.0.1", 14540 + args.id),
        vehicle=args.vehicle or ("127.0.0.1", 14580 + args.id), origin=args.origin, altitude_m=args.altitude,
        policy=args.policy, max_speed=args.max_speed, observation_range_m=args.observation_range,
        neighbours=args.neighbours, decision_hz=args.decision_hz, lockstep=not args.realtime, epoch_ns=args.epoch_ns)


def _configs(args: argparse.Namespace) -> list[AgentConfig]:
    if args.group is None:
        return [config_from_args(args)]
    if args.realtime:
        raise ConfigError("--group is for lockstep runs (on the wall clock a process serves one agent)")
    parser = build_parser()
    configs = []
    for argv in json.loads(args.group.read_text()):
        member = parser.parse_args(["--bus", args.bus, "--run", args.run, *argv])
        configs.append(config_from_args(member))
    return configs


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()
    from agents.env import warm_up
    from agents.process import AgentHost

    warm_up()  # the compiled observation, loaded before the first tick rather than during it

    args = parse_args(build_parser(), argv)
    if args.exit_with_parent:
        from contracts.lifecycle import exit_with_parent

        exit_with_parent()
    try:
        node = AgentHost(_configs(args))
    except (ConfigError, ValueError, OSError, HarnessError) as exc:
        print(f"agent: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: node.stop())
    try:
        node.run()
    except HarnessError as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0
