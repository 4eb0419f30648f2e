"""Options that several ``swarm`` subcommands share, read at the command line's edge."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path

FIRMWARE_VARIABLE = "ARDUPILOT_SITL"
"""The environment variable that names the ArduCopter SITL binary when ``--firmware`` does not."""


def add_firmware_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--firmware",
        type=Path,
        help='the ArduCopter SITL binary of vehicles with firmware = "ardupilot-sitl" that name none '
        f"(default: ${FIRMWARE_VARIABLE})",
    )


def firmware_binary(args: argparse.Namespace, environ: Mapping[str, str]) -> Path | None:
    """``--firmware``, else ``$ARDUPILOT_SITL`` of ``environ``, else None."""
    if args.firmware is not None:
        return Path(args.firmware)
    named = environ.get(FIRMWARE_VARIABLE)
    return Path(named) if named else None
