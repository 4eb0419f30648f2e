"""The vehicle process's command line as typed configs: ``python -m vehicles`` and ``swarm vehicle``.

``VehicleOptions`` is one vehicle; ``VehicleProcessConfig`` is the process (one vehicle, or a
group of them in lockstep) and how it joins a run's bus. The launcher fills them and calls
``to_argv()``; the process reads them back with ``from_args`` (``contracts.argv``).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from contracts.argv import (
    ADDRESS,
    FAULTS,
    FLOAT,
    INT,
    PAIR,
    PATH,
    STR,
    SWITCH,
    Address,
    ArgvConfig,
    Codec,
    nested,
    option,
    read_group,
)
from contracts.errors import ConfigError
from contracts.faults import FaultPlan
from contracts.geo import Home
from contracts.mavlink_url import parse_url
from vehicles.autopilot.personas import PERSONAS, persona
from vehicles.dynamics.model_params import Disturbances
from vehicles.dynamics.options import DisturbanceOptions

if TYPE_CHECKING:
    from vehicles.vehicle import VehicleConfig


def _home(text: str) -> Home:
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
        return Home(lat, lon, alt)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}: {exc}") from None


HOME = Codec(_home, lambda h: f"{h.lat_deg!r},{h.lon_deg!r},{h.alt_m!r}", "LAT,LON,ALT")


def _serial(text: str) -> tuple[str, int]:
    try:
        url = parse_url(f"serial://{text}")
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return url.device, url.baud


SERIAL = Codec(_serial, lambda s: f"{s[0]}:{s[1]}", "DEVICE[:BAUD]")


@dataclass(frozen=True)
class VehicleOptions(ArgvConfig):
    """One emulated vehicle as its command line gives it."""

    PROG = "vehicle"

    id: int = option("--id", "vehicle index N: system id N+1, ports 14580+N / 14540+N", INT, default=0)
    persona: str = option(
        "--persona", f"the autopilot it presents as: {', '.join(sorted(PERSONAS))}", STR, default="px4"
    )
    bind: Address | None = option(
        "--bind",
        "local HOST:PORT to receive on (default 127.0.0.1:14580+N; 0.0.0.0:PORT listens on every interface)",
        ADDRESS,
        default=None,
    )
    target: Address | None = option(
        "--target", "HOST:PORT to send to (default 127.0.0.1:14540+N)", ADDRESS, default=None
    )
    home: Home = option("--home", "LAT,LON,ALT of home (PX4 SITL's Zurich by default)", HOME, default_factory=Home)
    payload_kg: float = option("--payload", "payload mass at start, kg", FLOAT, default=0.0)
    update_hz: float = option(
        "--update-hz", "autopilot rate: position control, mode logic, handling of waiting input", FLOAT, default=10.0
    )
    disturbance: DisturbanceOptions = nested(DisturbanceOptions)
    tcp: Address | None = option(
        "--tcp",
        "also serve MAVLink on a TCP server at HOST:PORT (as ArduPilot SITL serves tcp:5760); wall clock only",
        ADDRESS,
        default=None,
    )
    serial: tuple[str, int] | None = option(
        "--serial",
        "also speak MAVLink on this serial device (57600 baud unless given); wall clock only",
        SERIAL,
        default=None,
    )
    offset_ne: tuple[float, float] = option(
        "--offset", "N,E of home in the scenario frame, m (positions in truth messages)", PAIR, default=(0.0, 0.0)
    )
    params: Path | None = option(
        "--params",
        "set these parameters at boot: a MAVProxy/Mission Planner file (NAME VALUE lines) or a "
        "QGroundControl .params file, in the persona's names",
        PATH,
        default=None,
    )

    signing_key: Path | None = option(
        "--signing-key", "boot with this MAVLink 2 signing key installed: take only signed frames", PATH, default=None
    )
    faults: FaultPlan | None = option(
        "--faults",
        "faults to play on simulated time: a JSON FaultPlan (contracts.faults; the launcher writes it)",
        FAULTS,
        default=None,
    )

    def __post_init__(self) -> None:
        persona(self.persona)
        if not all(math.isfinite(x) for x in self.offset_ne):
            raise ValueError("--offset must be finite")

    @property
    def disturbances(self) -> Disturbances:
        return self.disturbance.disturbances


@dataclass(frozen=True)
class VehicleProcessConfig(ArgvConfig):
    """A vehicle process: one vehicle standalone or on a run's bus, or a group of them in lockstep."""

    PROG = "python -m vehicles"

    vehicle: VehicleOptions = nested(VehicleOptions)
    duration_s: float | None = option("--duration", "stop after this many simulated seconds", FLOAT, default=None)
    bus: str | None = option(
        "--bus",
        "the run's Zenoh router, e.g. tcp/127.0.0.1:7447: publish ground truth and the raw link there",
        STR,
        default=None,
    )
    run: str = option("--run", "the run's key prefix swarm/RUN/", STR, default="run")
    lockstep_s: float | None = option(
        "--lockstep",
        "clocked by the link: one tick of this many seconds per datagram received (needs --bus)",
        FLOAT,
        default=None,
    )
    epoch_ns: int = option(
        "--epoch-ns",
        "on the wall clock: the run's t = 0 as Unix ns (bus messages are stamped against it)",
        INT,
        default=0,
    )
    exit_with_parent: bool = option(
        "--exit-with-parent", "get SIGTERM when the parent process dies", SWITCH, default=False
    )
    group: Path | None = option(
        "--group",
        "serve several vehicles in this process (lockstep): FILE is a JSON "
        "list of per-vehicle argument lists (VehicleOptions.to_argv)",
        PATH,
        default=None,
    )

    def __post_init__(self) -> None:
        if self.lockstep_s is not None and not self.bus:
            raise ValueError("--lockstep needs --bus")
        if self.lockstep_s is not None and not 0.001 <= self.lockstep_s <= 2.0:
            raise ValueError(f"--lockstep must be in [0.001, 2] s, got {self.lockstep_s}")
        if self.group is not None and self.lockstep_s is None:
            raise ValueError("--group needs --lockstep (on the wall clock a process serves one vehicle)")

    def members(self) -> tuple[VehicleOptions, ...]:
        """The vehicles it serves: ``vehicle``, or those of the group file; ``ConfigError`` if unreadable."""
        return (self.vehicle,) if self.group is None else read_group(self.group, VehicleOptions)

    def vehicle_config(self, v: VehicleOptions) -> VehicleConfig:
        """The runtime config of member ``v``: in lockstep one autopilot update and one datagram per
        tick, and only the agent may talk to it (its datagrams are the clock)."""
        from vehicles.mavlink.link import MAX_PAYLOAD
        from vehicles.vehicle import VehicleConfig

        lockstep: dict[str, Any] = (
            {}
            if self.lockstep_s is None
            else {"update_hz": 1.0 / self.lockstep_s, "datagram_bytes": MAX_PAYLOAD, "exclusive": True}
        )
        kwargs: dict[str, Any] = {
            "id": v.id,
            "tcp": v.tcp,
            "serial": v.serial,
            "persona": v.persona,
            "home": v.home,
            "payload_kg": v.payload_kg,
            "update_hz": v.update_hz,
            "disturbances": v.disturbances,
            "faults": v.faults or FaultPlan(),
            **lockstep,
        }
        if v.signing_key is not None:
            from vehicles.mavlink.signing import load_key

            kwargs["signing_key"] = load_key(v.signing_key)
        if v.params is not None:
            from vehicles.autopilot.param_files import load

            kwargs["params"] = load(v.params, v.persona)
        if v.bind is not None:
            kwargs["bind_host"], kwargs["bind_port"] = v.bind
        if v.target is not None:
            kwargs["target_host"], kwargs["target_port"] = v.target
        try:
            return VehicleConfig(**kwargs)
        except ValueError as exc:
            raise ConfigError(f"vehicle {v.id}: {exc}") from exc
