"""Options that several ``swarm`` subcommands share, read at the command line's edge."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path

from harness.run.firmware import FirmwareBinaries
from harness.run.grouping import parse_group

ARDUPILOT_VARIABLE = "ARDUPILOT_SITL"
"""The environment variable that names the ArduCopter SITL binary when ``--firmware`` does not."""
PX4_VARIABLE = "PX4_SITL"
"""The environment variable that names PX4's ``px4_sitl_default`` build folder when ``--px4`` does not."""


def add_firmware_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--firmware",
        type=Path,
        help='the ArduCopter SITL binary of vehicles with firmware = "ardupilot-sitl" that name none '
        f"(default: ${ARDUPILOT_VARIABLE})",
    )
    parser.add_argument(
        "--px4",
        type=Path,
        help='the PX4 build folder (px4_sitl_default) of vehicles with firmware = "px4-sitl" that name none '
        f"(default: ${PX4_VARIABLE})",
    )


def firmware_binaries(args: argparse.Namespace, environ: Mapping[str, str]) -> FirmwareBinaries:
    """``--firmware`` and ``--px4``, each else its variable of ``environ``, else None."""
    return FirmwareBinaries(
        ardupilot_sitl=_given(args.firmware, environ.get(ARDUPILOT_VARIABLE)),
        px4_sitl=_given(args.px4, environ.get(PX4_VARIABLE)),
    )


def _given(flag: Path | None, variable: str | None) -> Path | None:
    if flag is not None:
        return Path(flag)
    return Path(variable) if variable else None


def group_size(text: str) -> int | None:
    """``--group``: a size, or None for ``auto`` (``harness.run.grouping``)."""
    try:
        return parse_group(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
