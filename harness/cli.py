"""The ``swarm`` command line."""

from __future__ import annotations

import argparse
import sys

from harness import __version__


def build_parser() -> argparse.ArgumentParser:
    from vehicles import cli as vehicle_cli

    parser = argparse.ArgumentParser(prog="swarm", description="MAVLink swarm co-simulation harness.")
    parser.add_argument("--version", action="version", version=f"swarm {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    vehicle = sub.add_parser("vehicle", help="run one emulated vehicle (as python -m vehicles)")
    vehicle_cli.add_arguments(vehicle)
    vehicle.set_defaults(func=vehicle_cli.run)
    demo = sub.add_parser("demo", help="start a vehicle and fly it with a scripted client")
    demo.add_argument("--persona", choices=("px4", "ardupilot"), default="px4")
    demo.set_defaults(func=_demo)
    return parser


def _demo(args: argparse.Namespace) -> int:
    from harness.demo import fly_demo

    return fly_demo(args.persona)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
