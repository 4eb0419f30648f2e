"""Command line of the vehicle process: ``python -m vehicles`` and ``swarm vehicle``."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from contracts.errors import ConfigError
from vehicles.geo import Home
from vehicles.model_params import Disturbances
from vehicles.personas import PERSONAS

if TYPE_CHECKING:
    from vehicles.link import MavlinkLink
    from vehicles.node import VehicleHost
    from vehicles.vehicle import Vehicle, VehicleConfig

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """One BLAS thread for this process unless the caller chose otherwise.

    The model's matrices are tiny and fifty vehicle processes must not each start (and spin) a
    thread pool per core (docs/benchmarks.md). Effective only before numpy is first imported,
    which is why this module imports the process lazily.
    """
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")


def parse_args(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> argparse.Namespace:
    """``parser.parse_args``, where an option's value may start with a minus sign: argparse takes
    ``--home -35.36,149.17,584`` for two options (only a plain negative number passes), so each
    ``--opt VALUE`` whose option takes a value and whose value starts with ``-`` and a digit or
    a point is passed as ``--opt=VALUE``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    joined: list[str] = []
    i = 0
    while i < len(argv):
        action = parser._option_string_actions.get(argv[i]) if argv[i].startswith("--") else None
        if action is None:
            action = _subcommand_option(parser, joined, argv[i])
        value = argv[i + 1] if i + 1 < len(argv) else ""
        negative = len(value) > 1 and value[0] == "-" and value[1] in "0123456789."
        if action is not None and action.nargs != 0 and negative:
            joined.append(f"{argv[i]}={value}")
            i += 2
        else:
            joined.append(argv[i])
            i += 1
    return parser.parse_args(joined)


def _subcommand_option(parser: argparse.ArgumentParser, before: list[str], token: str) -> argparse.Action | None:
    """The action of ``token`` in the subcommand named first in ``before``, if any."""
    if not token.startswith("--"):
        return None
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for word in before:
                if word in action.choices:
                    return action.choices[word]._option_string_actions.get(token)
    return None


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


def _triple(text: str) -> tuple[float, float, float]:
    try:
        a, b, c = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers A,B,C, got {text!r}") from None
    return a, b, c


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B, got {text!r}") from None
    return a, b


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", type=int, default=0, help="vehicle index N: system id N+1, ports 14580+N / 14540+N")
    p.add_argument("--persona", choices=sorted(PERSONAS), default="px4")
    p.add_argument("--bind", type=_address, help="local HOST:PORT to receive on (default 127.0.0.1:14580+N; "
                   "0.0.0.0:PORT listens on every interface)")
    p.add_argument("--target", type=_address, help="HOST:PORT to send to (default 127.0.0.1:14540+N)")
    p.add_argument("--home", type=_home, default=Home(), help="LAT,LON,ALT of home (default PX4 SITL's)")
    p.add_argument("--payload", type=float, default=0.0, help="payload mass at start, kg")
    p.add_argument("--update-hz", type=float, default=10.0,
                   help="autopilot rate: position control, mode logic, handling of waiting input")
    p.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    p.add_argument("--wind", type=_triple, default=(0.0, 0.0, 0.0), help="mean wind N,E,D in m/s (default none)")
    p.add_argument("--gust", type=float, default=0.0, help="gust standard deviation, m/s")
    p.add_argument("--position-noise", type=float, default=0.0, help="position sensor noise, m")
    p.add_argument("--velocity-noise", type=float, default=0.0, help="velocity sensor noise, m/s")
    p.add_argument("--seed", type=int, default=0, help="seed of the wind and noise")
    bus = p.add_argument_group("run bus (used by swarm run)")
    bus.add_argument("--bus", metavar="ENDPOINT", help="the run's Zenoh router, e.g. tcp/127.0.0.1:7447: "
                     "publish ground truth and the raw link there")
    bus.add_argument("--run", default="run", help="the run's key prefix swarm/RUN/ (default: run)")
    bus.add_argument("--offset", type=_pair, default=(0.0, 0.0),
                     help="N,E of home in the scenario frame, m (positions in truth messages)")
    bus.add_argument("--lockstep", type=float, metavar="PERIOD_S",
                     help="clocked by the link: one tick of PERIOD_S per datagram received (needs --bus)")
    bus.add_argument("--epoch-ns", type=int, default=0,
                     help="on the wall clock: the run's t = 0 as Unix ns (bus messages are stamped against it)")
    bus.add_argument("--exit-with-parent", action="store_true",
                     help="get SIGTERM when the parent process dies (set by swarm run)")
    bus.add_argument("--group", type=Path, metavar="FILE",
                     help="serve several vehicles in this process (lockstep): FILE is a JSON list of "
                          "per-vehicle argument lists (--id, --persona, --bind, --target, --home, --offset, ...)")


def config_from_args(args: argparse.Namespace) -> VehicleConfig:
    from vehicles.link import MAX_PAYLOAD
    from vehicles.vehicle import VehicleConfig

    if min(args.gust, args.position_noise, args.velocity_noise) < 0:
        raise ConfigError("--gust, --position-noise and --velocity-noise must be >= 0")
    disturbances = Disturbances(wind_ned=args.wind, gust_std=args.gust, position_noise_std=args.position_noise,
                                velocity_noise_std=args.velocity_noise, seed=args.seed)
    kwargs = {"id": args.id, "persona": args.persona, "home": args.home, "payload_kg": args.payload,
              "update_hz": args.update_hz, "disturbances": disturbances}
    if args.lockstep is not None:
        if not args.bus:
            raise ConfigError("--lockstep needs --bus")
        kwargs["update_hz"] = 1.0 / args.lockstep  # one autopilot update per tick
        kwargs["datagram_bytes"] = MAX_PAYLOAD  # one datagram per tick
        kwargs["exclusive"] = True  # the agent is the clock: nobody else may tick it
    if args.bind:
        kwargs["bind_host"], kwargs["bind_port"] = args.bind
    if args.target:
        kwargs["target_host"], kwargs["target_port"] = args.target
    try:
        return VehicleConfig(**kwargs)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    one_blas_thread()
    if args.exit_with_parent:
        from contracts.lifecycle import exit_with_parent

        exit_with_parent()
    try:
        members = _members(args)
        server, links = _server(members, args)
    except (ConfigError, OSError, ValueError) as exc:
        print(f"vehicle: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    clock = f"lockstep {args.lockstep:g} s" if args.lockstep else "wall clock"
    for (config, _), link in zip(members, links):
        (host, port), target = link.address, config.target
        print(f"vehicle {config.id}: {config.persona} persona, system id {config.system_id}, "
              f"udp {host}:{port} -> {target[0]}:{target[1]}, {clock}", file=sys.stderr, flush=True)
    server.run(duration_s=args.duration)
    return 0


def _members(args: argparse.Namespace) -> list[tuple[VehicleConfig, tuple[float, float]]]:
    """(configuration, home in the scenario frame) of each vehicle this process serves."""
    if args.group is None:
        return [(config_from_args(args), args.offset)]
    if args.lockstep is None:
        raise ConfigError("--group needs --lockstep (on the wall clock a process serves one vehicle)")
    parser = argparse.ArgumentParser(prog=f"vehicle in {args.group}")
    add_arguments(parser)
    members = []
    for argv in json.loads(args.group.read_text()):
        member = parser.parse_args(argv)
        member.bus, member.lockstep = args.bus, args.lockstep
        members.append((config_from_args(member), member.offset))
    return members


def _server(members: list[tuple[VehicleConfig, tuple[float, float]]],
            args: argparse.Namespace) -> tuple[Vehicle | VehicleHost, list[MavlinkLink]]:
    """The bare vehicle, or the vehicles on a run's bus; with their links. The compiled model
    steps are loaded first, so that the first update does not wait for them (0.2-0.3 s)."""
    from vehicles.model import warm_up

    warm_up()
    if not args.bus:
        from vehicles.vehicle import Vehicle

        vehicle = Vehicle(members[0][0])
        return vehicle, [vehicle.link]
    from vehicles.node import BusOptions, Member, VehicleHost

    options = BusOptions(args.bus, args.run, args.lockstep, args.epoch_ns)
    host = VehicleHost([Member(config, offset) for config, offset in members], options)
    return host, [node.link for node in host.nodes]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vehicles", description="One emulated MAVLink vehicle.")
    add_arguments(parser)
    return run(parse_args(parser, argv))
