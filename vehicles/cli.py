"""Command line of the vehicle process: ``python -m vehicles`` and ``swarm vehicle``."""

from __future__ import annotations

import os
import signal
import sys
from typing import TYPE_CHECKING

from contracts.argv import parse_args
from contracts.errors import ConfigError
from vehicles.config import VehicleOptions, VehicleProcessConfig

if TYPE_CHECKING:
    from vehicles.mavlink.link import MavlinkLink
    from vehicles.node import VehicleHost
    from vehicles.vehicle import Vehicle

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """One BLAS thread for this process unless the caller chose otherwise.

    The model's matrices are tiny and fifty vehicle processes must not each start (and spin) a
    thread pool per core (docs/benchmarks.md). Effective only before numpy is first imported,
    which is why this module imports the process lazily.
    """
    for var in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")


def run(config: VehicleProcessConfig) -> int:
    one_blas_thread()
    if config.exit_with_parent:
        from contracts.lifecycle import exit_with_parent

        exit_with_parent()
    try:
        members = config.members()
        server, links = _server(config, members)
    except (ConfigError, OSError, ValueError) as exc:
        print(f"vehicle: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    clock = f"lockstep {config.lockstep_s:g} s" if config.lockstep_s else "wall clock"
    for member, link in zip(members, links):
        (host, port), target = link.address, config.vehicle_config(member).target
        print(
            f"vehicle {member.id}: {member.persona} persona, system id {member.id + 1}, "
            f"udp {host}:{port} -> {target[0]}:{target[1]}, {clock}",
            file=sys.stderr,
            flush=True,
        )
    server.run(duration_s=config.duration_s)
    return 0


def _server(
    config: VehicleProcessConfig, members: tuple[VehicleOptions, ...]
) -> tuple[Vehicle | VehicleHost, list[MavlinkLink]]:
    """The bare vehicle, or the vehicles on a run's bus; with their links. The compiled model
    steps are loaded first, so that the first update does not wait for them (0.2-0.3 s)."""
    from vehicles.dynamics.model import warm_up

    warm_up()
    if not config.bus:
        from vehicles.vehicle import Vehicle

        vehicle = Vehicle(config.vehicle_config(members[0]))
        return vehicle, [vehicle.link]
    from vehicles.node import BusOptions, Member, VehicleHost

    options = BusOptions(config.bus, config.run, config.lockstep_s, config.epoch_ns)
    host = VehicleHost([Member(config.vehicle_config(m), m.offset_ne) for m in members], options)
    return host, [node.link for node in host.nodes]


BACKENDS = ("mavlink", "ardupilot-json", "px4-hil")
"""``--backend``: the emulated autopilot speaking MAVLink (the default), or the identified model as
the physics of ArduPilot SITL's JSON interface (``vehicles.firmware_physics.ardupilot_json``) or
of PX4 SITL's simulator interface (``vehicles.firmware_physics.px4_hil``)."""


def split_backend(argv: list[str]) -> tuple[str, list[str]]:
    """The ``--backend`` of a vehicle command line (``--backend X`` or ``--backend=X``) and the rest."""
    rest, backend, i = [], BACKENDS[0], 0
    while i < len(argv):
        word = argv[i]
        if word == "--backend" and i + 1 < len(argv):
            backend, i = argv[i + 1], i + 2
            continue
        if word.startswith("--backend="):
            backend = word.split("=", 1)[1]
        else:
            rest.append(word)
        i += 1
    return backend, rest


def main(argv: list[str] | None = None) -> int:
    backend, argv = split_backend(list(sys.argv[1:] if argv is None else argv))
    if backend not in BACKENDS:
        print(f"vehicle: --backend {backend!r}: one of {', '.join(BACKENDS)}", file=sys.stderr)
        return 2
    if backend == "ardupilot-json":
        from vehicles.firmware_physics.ardupilot_json import main as json_main

        return json_main(argv)
    if backend == "px4-hil":
        from vehicles.firmware_physics.px4_hil import main as hil_main

        return hil_main(argv)
    parser = VehicleProcessConfig.parser()
    parser.description = (
        "One emulated MAVLink vehicle. --backend ardupilot-json or px4-hil instead serves the model as "
        "the physics of ArduPilot SITL or PX4 SITL (see --backend ardupilot-json --help, --backend px4-hil --help)."
    )
    try:
        config = VehicleProcessConfig.from_namespace(parse_args(parser, argv))
    except ConfigError as exc:
        print(f"vehicle: {exc}", file=sys.stderr)
        return 2
    return run(config)
