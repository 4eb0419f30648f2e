"""The scenario as the harness and the agents read it: frozen dataclasses, every field checked
(``agents.scenario.validation`` makes them only from a file it has validated whole).

Coordinates are metres north and east of the environment's centre, whose WGS-84 position is
``environment.origin``; the environment spans ``size_m`` around it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from contracts.errors import ConfigError
from contracts.geo import Home
from contracts.mavlink_url import MavlinkUrl

Point = tuple[float, float]
CLOCKS = ("lockstep", "realtime")
ARDUPILOT_SITL, PX4_SITL = "ardupilot-sitl", "px4-sitl"
FIRMWARES = (ARDUPILOT_SITL, PX4_SITL)
SIH, MODEL = "sih", "model"
PHYSICS = {ARDUPILOT_SITL: (MODEL,), PX4_SITL: (SIH, MODEL)}
"""What each firmware may fly (its first the default): the identified model (ArduPilot's JSON
physics, PX4's simulator interface), or PX4's own SIH."""
"""Firmware a vehicle entry can name for the harness to start: ArduCopter SITL on the identified
model, PX4 SITL on its own SIH physics (wall clock only: SIH paces itself)."""
ON_END = ("land", "rtl", "hold")
"""What an agent leaves its vehicle doing when it stops: a hold, then land or RTL (or the hold)."""
FAULTS = ("kill", "freeze", "link", "radio", "gps_loss", "battery")
ACTIONS = ("drop_payload", "new_target", *FAULTS)
PROCESSES = ("vehicle", "agent", "recorder")
"""The processes a kill or freeze strikes."""


@dataclass(frozen=True)
class Problem:
    field: str
    reason: str
    line: int | None = None


class ScenarioError(ConfigError):
    """A scenario file is invalid. ``problems`` lists every finding; the message shows them all."""

    def __init__(self, source: str, problems: list[Problem]) -> None:
        self.source = source
        self.problems = problems
        lines = [f"{source}:{p.line if p.line else '?'}: {p.field}: {p.reason}" for p in problems]
        super().__init__(f"{len(problems)} problem(s) in {source}:\n" + "\n".join(lines))


@dataclass(frozen=True)
class Environment:
    size_m: Point
    """Extent north and east, centred on the origin."""
    origin: Home
    altitude_m: float
    """Flight height above the origin."""
    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Mean wind, m/s north, east, down (every vehicle feels the same mean wind)."""
    gust_std_mps: float = 0.0
    """Standard deviation of each vehicle's gusts, m/s, drawn from the run's seed."""
    position_noise_m: float = 0.0
    """Standard deviation of the position the autopilots measure, m."""
    velocity_noise_mps: float = 0.0
    """Standard deviation of the velocity the autopilots measure, m/s."""

    def contains(self, p: Point) -> bool:
        return abs(p[0]) <= self.size_m[0] / 2 and abs(p[1]) <= self.size_m[1] / 2


@dataclass(frozen=True)
class VehicleSpec:
    index: int
    start: Point
    target: Point
    payload_kg: float = 0.0
    persona: str = "px4"
    mavlink: MavlinkUrl | None = None
    """An autopilot (PX4 or ArduPilot, SITL or hardware) at this URL instead of an emulator."""
    system_id: int | None = None
    """The external autopilot's MAVLink system id; None: the first autopilot heard on the link."""
    firmware: str | None = None
    """Real firmware the harness starts (``FIRMWARES``: ``ardupilot-sitl``, ArduCopter SITL with
    ``vehicles --backend ardupilot-json`` as its physics; ``px4-sitl``, PX4 SITL on SIH); its agent
    flies it over MAVLink as any autopilot (``mavlink`` is then the URL the run gives it)."""
    firmware_path: Path | None = None
    """The firmware's binary (PX4: its build folder); None: ``$ARDUPILOT_SITL`` or ``$PX4_SITL``
    when the run starts."""
    physics: str | None = None
    """What the firmware flies (``PHYSICS``): ``model``, the identified model (``vehicles
    --backend ardupilot-json`` or ``px4-hil``, in lockstep with the firmware); ``sih``, PX4's own
    SIH on the wall clock. None for a vehicle that is not firmware the harness starts."""

    @property
    def on_sih(self) -> bool:
        """PX4 SITL on its own SIH physics: no wind, noise or payload of ours, the wall clock only."""
        return self.physics == SIH

    @property
    def external(self) -> bool:
        """An autopilot (at a URL, or firmware the harness starts): its agent flies it over its own
        MAVLink link, not the emulator's; on the wall clock, or for firmware also in lockstep."""
        return self.mavlink is not None or self.firmware is not None


@dataclass(frozen=True)
class AgentSpec:
    policy: str
    """``builtin:NAME``, ``bundled:NAME`` (a trained actor shipped in ``agents.policies``) or a
    policy file (resolved next to the scenario file)."""
    max_speed: float
    observation_range_m: float
    neighbours: int
    decision_hz: float
    on_end: str = "land"
    """What each agent of an autopilot leaves it doing when the run ends, is interrupted or the
    agent fails: ``land`` or ``rtl`` after a hold, or ``hold``."""
    signing_key: Path | None = None
    """A MAVLink 2 signing key file (resolved next to the scenario): every agent signs with it,
    and every emulated vehicle boots with it and takes only signed frames. The key itself is
    never in the scenario, nor in a recording."""


@dataclass(frozen=True)
class Safety:
    """Limits every agent enforces before it sends a setpoint (``agents.companion.safety``)."""

    fence_margin_m: float
    """The geofence is the environment's area plus this margin on every side."""
    max_altitude_m: float
    """No setpoint climbs above this height over home."""
    max_speed_mps: float
    """No horizontal setpoint is faster."""
    start_tolerance_m: float
    """An external vehicle must be this close to its start before its agent arms it."""


@dataclass(frozen=True)
class Fault:
    """What a fault of the timeline does (docs/faults.md). Which fields count depends on the action:

    - ``kill``, ``freeze``: ``process`` (SIGKILL; SIGSTOP, then SIGCONT after ``for_s``);
    - ``link`` (a vehicle's MAVLink), ``radio`` (an agent's Zenoh): ``drop``, ``delay_ms``, ``for_s``;
    - ``gps_loss``: ``for_s``;
    - ``battery``: ``level``.
    """

    process: str = ""
    """kill, freeze: ``vehicle``, ``agent`` or ``recorder`` (the process that serves the listed
    vehicles or agents: with grouping, the whole group)."""
    for_s: float | None = None
    """How long it lasts: a freeze in wall seconds (in lockstep simulated time stands still
    meanwhile); link, radio, gps_loss in simulated seconds. None: to the end of the run."""
    drop: float = 0.0
    """link, radio: the share of messages lost, 0..1 (``drop_percent`` in the file)."""
    delay_ms: float = 0.0
    """link, radio: how late the others arrive."""
    level: float = 0.0
    """battery: what remains, 0..1 of the capacity (``level_percent`` in the file)."""


@dataclass(frozen=True)
class TimelineEvent:
    action: str
    """``drop_payload``, ``new_target``, or a fault (``FAULTS``, with ``fault``)."""
    at_s: float | None
    """Simulated time, or None: on arrival (all listed vehicles within the goal radius)."""
    vehicles: tuple[int, ...]
    targets: tuple[Point, ...] = ()
    fault: Fault | None = None


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    seed: int
    duration_s: float
    clock: str
    environment: Environment
    vehicles: tuple[VehicleSpec, ...]
    agents: AgentSpec
    timeline: tuple[TimelineEvent, ...]
    goal_radius_m: float
    safety: Safety
    source: str = field(default="<string>", compare=False)

    @property
    def faults(self) -> tuple[TimelineEvent, ...]:
        """The timeline's faults (each at its own time, whatever its place in the file)."""
        return tuple(e for e in self.timeline if e.fault is not None)

    @property
    def events(self) -> tuple[TimelineEvent, ...]:
        """The timeline's other events (targets, payload drops), fired in file order."""
        return tuple(e for e in self.timeline if e.fault is None)
