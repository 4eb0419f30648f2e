"""Scenario files: TOML, validated completely before anything starts.

A scenario describes the environment, the vehicles (a list, or a fleet generated from a count
and layouts), the agents, a timeline of events, the success criterion, a duration limit, the
seed and the clock mode. Every problem in a file is collected and reported at once, each naming
the file, the field, the line where it can be found and the reason (``ScenarioError``).

Coordinates are metres north and east of the environment's centre, whose WGS-84 position is
``environment.origin``; the environment spans ``size_m`` around it.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents import policies
from agents.companion.safety import ON_END
from contracts import portable
from contracts.errors import ConfigError
from contracts.mavlink_url import MavlinkUrl, parse_url
from vehicles.autopilot.geo import Home
from vehicles.autopilot.personas import PERSONAS
from vehicles.mavlink import signing

Point = tuple[float, float]
CLOCKS = ("lockstep", "realtime")
FIRMWARES = ("ardupilot-sitl",)
"""Firmware a vehicle entry can name for the harness to start on the identified model."""
VEHICLE_KEYS = {"start", "target", "payload_kg", "persona", "mavlink", "system_id", "firmware", "firmware_path"}
FAULTS = ("kill", "freeze", "link", "radio", "gps_loss", "battery")
ACTIONS = ("drop_payload", "new_target", *FAULTS)
PROCESSES = ("vehicle", "agent", "recorder")
MAX_FREEZE_S = 600.0
FAULT_TAKES = {
    "kill": {"process"},
    "freeze": {"process", "for_s"},
    "link": {"drop_percent", "delay_ms", "for_s"},
    "radio": {"drop_percent", "delay_ms", "for_s"},
    "gps_loss": {"for_s"},
    "battery": {"level_percent"},
}
"""The fields each fault action takes, beside action, at_s and vehicles."""
FAULT_FIELDS = set().union(*FAULT_TAKES.values())
LAYOUTS = ("grid", "line", "circle", "random")
RANDOM_MARGIN_M = 5.0
"""A random layout keeps this far inside the environment's edges."""
MIN_SEPARATION_M = 1.0
"""Closest two vehicles may start (or be sent) to each other."""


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
    """Real firmware the harness starts on the identified model (``FIRMWARES``: ``ardupilot-sitl``,
    ArduCopter SITL with ``vehicles --backend ardupilot-json`` as its physics); its agent flies it
    over MAVLink as any autopilot (``mavlink`` is then the URL the run gives it)."""
    firmware_path: Path | None = None
    """The firmware's binary; None: ``$ARDUPILOT_SITL`` when the run starts."""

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


# ----------------------------------------------------------------------------- loading
def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; ``ScenarioError`` lists every problem."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ScenarioError(str(p), [Problem("(file)", f"cannot read: {exc.strerror}")]) from None
    return parse_scenario(text, str(p), base_dir=p.parent)


def parse_scenario(text: str, source: str = "<string>", base_dir: Path | None = None) -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"line (\d+)", str(exc))
        raise ScenarioError(source, [Problem("(syntax)", str(exc), int(match.group(1)) if match else None)]) from None
    checker = _Checker(text, base_dir)
    scenario = checker.scenario(data, source)
    if checker.problems:
        raise ScenarioError(source, checker.problems)
    assert scenario is not None
    return scenario


# ----------------------------------------------------------------------------- checking
class _Checker:
    """Walks the parsed TOML, collecting problems instead of stopping at the first."""

    def __init__(self, text: str, base_dir: Path | None) -> None:
        self.lines = _key_lines(text)
        self.base_dir = base_dir
        self.problems: list[Problem] = []

    def fail(self, path: str, reason: str) -> None:
        self.problems.append(Problem(path, reason, self.lines.get(path) or self.lines.get(path.rsplit(".", 1)[0])))

    # generic readers ------------------------------------------------------------
    def known(self, table: dict, path: str, allowed: set[str]) -> None:
        for key in table:
            if key not in allowed:
                self.fail(_join(path, key), f"unknown field (known: {', '.join(sorted(allowed))})")

    def number(
        self,
        table: dict,
        path: str,
        key: str,
        default: float | None = None,
        lo: float = -math.inf,
        hi: float = math.inf,
        positive: bool = False,
    ) -> float:
        where = _join(path, key)
        value = table.get(key, default)
        if value is None:
            self.fail(where, "required")
            return math.nan
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            self.fail(where, f"must be a number, got {value!r}")
            return math.nan
        if positive and value <= 0:
            self.fail(where, f"must be > 0, got {value}")
        elif not lo <= value <= hi:
            self.fail(where, f"must be in [{lo:g}, {hi:g}], got {value}")
        return float(value)

    def integer(self, table: dict, path: str, key: str, default: int | None, lo: int, hi: int) -> int:
        where = _join(path, key)
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(where, f"must be an integer, got {value!r}" if value is not None else "required")
            return lo
        if not lo <= value <= hi:
            self.fail(where, f"must be in [{lo}, {hi}], got {value}")
        return value

    def choice(self, table: dict, path: str, key: str, default: str | None, options: tuple[str, ...]) -> str:
        where = _join(path, key)
        value = table.get(key, default)
        if value not in options:
            self.fail(where, f"must be one of {', '.join(options)}, got {value!r}" if value is not None else "required")
            return options[0]
        return value

    def text(self, table: dict, path: str, key: str, default: str | None = None) -> str:
        value = table.get(key, default)
        if not isinstance(value, str):
            self.fail(_join(path, key), "required" if value is None else f"must be a string, got {value!r}")
            return ""
        return value

    def point(self, value: Any, where: str, env: Environment | None) -> Point:
        ok = (
            isinstance(value, list)
            and len(value) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        )
        if not ok:
            self.fail(where, f"must be [north, east] in metres, got {value!r}")
            return (0.0, 0.0)
        p = (float(value[0]), float(value[1]))
        if env is not None and not env.contains(p):
            self.fail(where, f"{list(p)} is outside the {env.size_m[0]:g} x {env.size_m[1]:g} m environment")
        return p

    def table(self, data: dict, key: str, required: bool = True) -> dict:
        value = data.get(key)
        if value is None:
            if required:
                self.fail(key, "required table is missing")
            return {}
        if not isinstance(value, dict):
            self.fail(key, "must be a table")
            return {}
        return value

    # sections -------------------------------------------------------------------
    def scenario(self, data: dict, source: str) -> Scenario | None:
        self.known(
            data,
            "",
            {
                "name",
                "description",
                "seed",
                "duration_s",
                "clock",
                "environment",
                "vehicles",
                "fleet",
                "agents",
                "timeline",
                "success",
                "safety",
            },
        )
        env = self.environment(self.table(data, "environment"))
        vehicles = self.vehicles(data, env)
        agents = self.agents(self.table(data, "agents"))
        success = self.table(data, "success", required=False)
        self.known(success, "success", {"goal_radius_m"})
        goal = self.number(success, "success", "goal_radius_m", 2.0, positive=True)
        timeline = self.timeline(data.get("timeline", []), env, len(vehicles))
        scenario = Scenario(
            name=self.text(data, "", "name"),
            description=self.text(data, "", "description", ""),
            seed=self.integer(data, "", "seed", 0, 0, 2**32 - 1),
            duration_s=self.number(data, "", "duration_s", positive=True),
            clock=self.clock(data, vehicles),
            environment=env,
            vehicles=tuple(vehicles),
            agents=agents,
            timeline=tuple(timeline),
            goal_radius_m=goal,
            safety=self.safety(self.table(data, "safety", required=False), env, agents),
            source=source,
        )
        return scenario

    def safety(self, t: dict, env: Environment, agents: AgentSpec) -> Safety:
        """Defaults that never bind in a flight the scenario describes: the ceiling 10 m over the
        flight height, the speed limit 1.5 x max_speed (an actor commands each axis up to
        max_speed, so up to 1.41 x in a diagonal)."""
        self.known(t, "safety", {"fence_margin_m", "max_altitude_m", "max_speed_mps", "start_tolerance_m"})
        ceiling = self.number(t, "safety", "max_altitude_m", env.altitude_m + 10.0, positive=True)
        if ceiling < env.altitude_m:
            self.fail("safety.max_altitude_m", f"{ceiling:g} m is below the flight height of {env.altitude_m:g} m")
        speed = self.number(t, "safety", "max_speed_mps", 1.5 * agents.max_speed, positive=True)
        return Safety(
            fence_margin_m=self.number(t, "safety", "fence_margin_m", 10.0, lo=0.0, hi=1e4),
            max_altitude_m=ceiling,
            max_speed_mps=speed,
            start_tolerance_m=self.number(t, "safety", "start_tolerance_m", 5.0, positive=True),
        )

    def environment(self, t: dict) -> Environment:
        self.known(
            t,
            "environment",
            {"size_m", "origin", "altitude_m", "wind_mps", "gust_std_mps", "position_noise_m", "velocity_noise_mps"},
        )
        size = t.get("size_m")
        if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int | float) and v > 0 for v in size)):
            self.fail("environment.size_m", f"must be [north, east] extents > 0 in metres, got {size!r}")
            size = [1e9, 1e9]
        origin = t.get("origin", [Home().lat_deg, Home().lon_deg, Home().alt_m])
        try:
            home = Home(*(float(v) for v in origin))
        except (TypeError, ValueError):
            self.fail("environment.origin", f"must be [lat_deg, lon_deg, alt_m], got {origin!r}")
            home = Home()
        altitude = self.number(t, "environment", "altitude_m", 10.0, lo=1.0, hi=500.0)
        wind = t.get("wind_mps", [0.0, 0.0, 0.0])
        if not (isinstance(wind, list) and len(wind) == 3 and all(isinstance(v, int | float) for v in wind)):
            self.fail("environment.wind_mps", f"must be [north, east, down] in m/s, got {wind!r}")
            wind = [0.0, 0.0, 0.0]
        noise = {
            key: self.number(t, "environment", key, 0.0, lo=0.0, hi=20.0)
            for key in ("gust_std_mps", "position_noise_m", "velocity_noise_mps")
        }
        return Environment(
            size_m=(float(size[0]), float(size[1])),
            origin=home,
            altitude_m=altitude,
            wind_ned=(float(wind[0]), float(wind[1]), float(wind[2])),
            **noise,
        )

    def clock(self, data: dict, vehicles: list[VehicleSpec]) -> str:
        """Lockstep by default; the wall clock by default when any vehicle is an autopilot, and
        only it for an autopilot at a URL (firmware the harness starts is clocked by its physics)."""
        external = next((v.index for v in vehicles if v.mavlink is not None), None)
        firmware = next((v.index for v in vehicles if v.firmware is not None), None)
        default = "lockstep" if external is None and firmware is None else "realtime"
        clock = self.choice(data, "", "clock", default, CLOCKS)
        if external is not None and clock == "lockstep":
            self.fail(
                "clock",
                f"lockstep needs every vehicle emulated or firmware the harness starts, and vehicles[{external}] "
                'is an autopilot at a URL (mavlink = ...): use clock = "realtime"',
            )
        return clock

    def vehicles(self, data: dict, env: Environment) -> list[VehicleSpec]:
        listed, fleet = data.get("vehicles"), data.get("fleet")
        if (listed is None) == (fleet is None):
            self.fail("vehicles", "give either [[vehicles]] entries or one [fleet] table")
            return []
        specs = self.vehicle_list(listed, env) if listed is not None else self.fleet(fleet, env)
        if not 1 <= len(specs) <= 253:
            self.fail("vehicles", f"need 1..253 vehicles (system ids 1..254), got {len(specs)}")
        self.separated([s.start for s in specs], "start")
        self.separated([s.target for s in specs], "target")
        self.one_autopilot_each(specs)
        return specs

    def one_autopilot_each(self, specs: list[VehicleSpec]) -> None:
        """Vehicles on one link must be told apart by their system ids."""
        by_link: dict[str, list[VehicleSpec]] = {}
        for s in specs:
            if s.mavlink is not None:
                by_link.setdefault(s.mavlink.url, []).append(s)
        for url, group in by_link.items():
            ids = [s.system_id for s in group]
            if len(group) > 1 and (None in ids or len(set(ids)) < len(ids)):
                listed = ", ".join(str(s.index) for s in group)
                self.fail(
                    f"vehicles[{group[-1].index}].system_id",
                    f"vehicles {listed} share the link {url}: give each its own system_id",
                )

    def vehicle_list(self, listed: Any, env: Environment) -> list[VehicleSpec]:
        if not isinstance(listed, list) or not all(isinstance(v, dict) for v in listed):
            self.fail("vehicles", "must be an array of tables ([[vehicles]])")
            return []
        specs = []
        for i, v in enumerate(listed):
            path = f"vehicles[{i}]"
            self.known(v, path, VEHICLE_KEYS)
            spec = VehicleSpec(
                index=i,
                start=self.point(v.get("start"), f"{path}.start", env),
                target=self.point(v.get("target"), f"{path}.target", env),
                payload_kg=self.number(v, path, "payload_kg", 0.0, lo=0.0, hi=20.0),
                persona=self.choice(v, path, "persona", "px4", tuple(PERSONAS)),
            )
            if "firmware" in v or "firmware_path" in v:
                spec = self.firmware(v, path, spec)
            elif "mavlink" in v or "system_id" in v:
                spec = self.external(v, path, spec)
            specs.append(spec)
        return specs

    def firmware(self, v: dict, path: str, spec: VehicleSpec) -> VehicleSpec:
        """An entry that names firmware for the harness to start on the identified model: no URL
        (the run gives it one), no persona (the firmware is what it is); a payload is the physics'."""
        if "firmware" not in v:
            self.fail(f"{path}.firmware_path", 'only with firmware = "ardupilot-sitl"')
            return spec
        for other in ("mavlink", "system_id", "persona"):
            if other in v:
                self.fail(f"{path}.{other}", "not with firmware: the harness starts it and gives it its link")
        binary = None
        if "firmware_path" in v:
            name = self.text(v, path, "firmware_path")
            binary = Path(name) if self.base_dir is None else self.base_dir / name
        kind = self.choice(v, path, "firmware", None, FIRMWARES)
        return dataclasses.replace(spec, firmware=kind, firmware_path=binary)

    def external(self, v: dict, path: str, spec: VehicleSpec) -> VehicleSpec:
        """An entry that names an autopilot: its URL, its system id if given. What only an
        emulator has (a persona, a payload to start with) is refused: the autopilot says what it is."""
        if "mavlink" not in v:
            self.fail(f"{path}.system_id", "only for an external vehicle (mavlink = URL)")
            return spec
        try:
            url = parse_url(v["mavlink"])
        except ConfigError as exc:
            self.fail(f"{path}.mavlink", str(exc))
            url = None
        for emulated in ("persona", "payload_kg"):
            if emulated in v:
                self.fail(
                    f"{path}.{emulated}", "only for an emulated vehicle: an external one is what its autopilot is"
                )
        system_id = self.integer(v, path, "system_id", None, 1, 254) if "system_id" in v else None
        return dataclasses.replace(spec, mavlink=url, system_id=system_id)

    def fleet(self, fleet: Any, env: Environment) -> list[VehicleSpec]:
        if not isinstance(fleet, dict):
            self.fail("fleet", "must be a table")
            return []
        self.known(fleet, "fleet", {"count", "start", "target", "payload_kg", "persona"})
        count = self.integer(fleet, "fleet", "count", None, 1, 253)
        starts = self.layout(fleet.get("start"), "fleet.start", count, env)
        targets = self.layout(fleet.get("target"), "fleet.target", count, env)
        payload = self.number(fleet, "fleet", "payload_kg", 0.0, lo=0.0, hi=20.0)
        persona = self.choice(fleet, "fleet", "persona", "px4", tuple(PERSONAS))
        return [VehicleSpec(i, s, t, payload, persona) for i, (s, t) in enumerate(zip(starts, targets))]

    def layout(self, spec: Any, path: str, count: int, env: Environment) -> list[Point]:
        if not isinstance(spec, dict):
            self.fail(path, 'must be a table: { layout = "grid" | "line" | "circle" | "random", ... }')
            return [(0.0, 0.0)] * count
        self.known(spec, path, {"layout", "center", "spacing_m", "radius_m", "heading_deg", "seed"})
        kind = self.choice(spec, path, "layout", None, LAYOUTS)
        if kind == "random" or "seed" in spec:
            return self.random_layout(spec, path, count, env)
        center = self.point(spec.get("center", [0.0, 0.0]), f"{path}.center", env)
        spacing = self.number(spec, path, "spacing_m", 5.0, positive=True)
        radius = self.number(spec, path, "radius_m", 20.0, positive=True)
        heading = math.radians(self.number(spec, path, "heading_deg", 90.0, lo=-360.0, hi=360.0))
        points = formation(kind, count, center, spacing, radius, heading)
        outside = [p for p in points if not env.contains(p)]
        if outside:
            self.fail(path, f"{len(outside)} of {count} positions fall outside the environment")
        return points

    def random_layout(self, spec: dict, path: str, count: int, env: Environment) -> list[Point]:
        """``{ layout = "random", seed = S, spacing_m = 5 }``: uniform in the environment (less a
        margin), each point ``spacing_m`` from the others, as the training environment draws them."""
        if spec.get("layout") != "random":
            self.fail(f"{path}.seed", 'only for layout = "random"')
        self.known(spec, path, {"layout", "seed", "spacing_m"})
        seed = self.integer(spec, path, "seed", None, 0, 2**63 - 1)
        spacing = self.number(spec, path, "spacing_m", 5.0, lo=MIN_SEPARATION_M, hi=100.0)
        half = (env.size_m[0] / 2 - RANDOM_MARGIN_M, env.size_m[1] / 2 - RANDOM_MARGIN_M)
        if min(half) <= 0 or count * spacing**2 > 0.25 * 4 * half[0] * half[1]:  # sparse: drawn fast
            self.fail(path, f"{count} points {spacing:g} m apart do not fit in the environment")
            return [(0.0, 0.0)] * count
        return random_layout(count, seed, half, spacing)

    def separated(self, points: list[Point], what: str) -> None:
        for i in range(len(points)):
            for j in range(i + 1, len(points)):
                if portable.hypot(points[i][0] - points[j][0], points[i][1] - points[j][1]) < MIN_SEPARATION_M:
                    self.fail(f"vehicles[{j}].{what}", f"within {MIN_SEPARATION_M:g} m of vehicles[{i}].{what}")
                    return

    def agents(self, t: dict) -> AgentSpec:
        self.known(
            t,
            "agents",
            {"policy", "max_speed", "observation_range_m", "neighbours", "decision_hz", "on_end", "signing_key"},
        )
        policy = self.text(t, "agents", "policy", policies.DEFAULT)
        if policy.startswith(policies.PREFIX):
            if policies.path(policy) is None:
                self.fail(
                    "agents.policy",
                    f"no bundled policy {policy!r}; bundled: "
                    + (", ".join(f"bundled:{b}" for b in policies.names()) or "none"),
                )
        elif policy.startswith(policies.BUILTIN_PREFIX):
            if policy not in policies.BUILTINS:
                self.fail("agents.policy", f"unknown built-in {policy!r}; built-ins: " + ", ".join(policies.BUILTINS))
        else:
            resolved = Path(policy) if self.base_dir is None else self.base_dir / policy
            if not resolved.is_file():
                self.fail("agents.policy", f"policy file {str(resolved)!r} does not exist")
            policy = str(resolved)
        return AgentSpec(
            policy=policy,
            max_speed=self.number(t, "agents", "max_speed", None, lo=0.1, hi=30.0),
            observation_range_m=self.number(t, "agents", "observation_range_m", 50.0, positive=True),
            neighbours=self.integer(t, "agents", "neighbours", 2, 0, 16),
            decision_hz=self.number(t, "agents", "decision_hz", 10.0, lo=0.5, hi=100.0),
            on_end=self.choice(t, "agents", "on_end", "land", ON_END),
            signing_key=self.signing_key(t),
        )

    def signing_key(self, t: dict) -> Path | None:
        if "signing_key" not in t:
            return None
        name = self.text(t, "agents", "signing_key")
        path = Path(name) if self.base_dir is None else self.base_dir / name
        try:
            signing.load_key(path)
        except ConfigError as exc:
            self.fail("agents.signing_key", str(exc))
        return path.resolve()

    def timeline(self, events: Any, env: Environment, count: int) -> list[TimelineEvent]:
        if not isinstance(events, list) or not all(isinstance(e, dict) for e in events):
            self.fail("timeline", "must be an array of tables ([[timeline]])")
            return []
        return [self.timeline_event(e, f"timeline[{i}]", env, count) for i, e in enumerate(events)]

    def timeline_event(self, e: dict, path: str, env: Environment, count: int) -> TimelineEvent:
        self.known(e, path, {"action", "at_s", "on", "vehicles", "targets", *FAULT_FIELDS})
        action = self.choice(e, path, "action", None, ACTIONS)
        at_s = None
        if ("at_s" in e) == ("on" in e):
            self.fail(path, 'give either at_s = SECONDS or on = "arrival"')
        elif "at_s" in e:
            at_s = self.number(e, path, "at_s", positive=True)
        else:
            self.choice(e, path, "on", None, ("arrival",))
        ids = e.get("vehicles", list(range(count)))
        if not isinstance(ids, list) or not ids or not all(_index(v) and 0 <= v < count for v in ids):
            self.fail(f"{path}.vehicles", f"must list vehicle indices in 0..{count - 1}, got {ids!r}")
            ids = []
        points = e.get("targets", [])
        if not isinstance(points, list):
            self.fail(f"{path}.targets", f"must be an array of [north, east] points, got {points!r}")
            points = []
        targets = tuple(self.point(p, f"{path}.targets[{k}]", env) for k, p in enumerate(points))
        if action == "new_target" and len(targets) != len(ids):
            self.fail(f"{path}.targets", f"needs one target per listed vehicle ({len(ids)}), got {len(targets)}")
        if action != "new_target" and targets:
            self.fail(f"{path}.targets", f"{action} takes no targets")
        fault = self.fault(e, path, action) if action in FAULTS else None
        if fault is None:
            for key in FAULT_FIELDS & set(e):
                self.fail(f"{path}.{key}", f"{action} takes no {key}")
        elif fault.process == "recorder":
            ids = []
        return TimelineEvent(action=action, at_s=at_s, vehicles=tuple(ids), targets=targets, fault=fault)

    def fault(self, e: dict, path: str, action: str) -> Fault:
        """The fields of a fault event: each action takes its own (``Fault``), and a time."""
        if "on" in e:
            self.fail(f"{path}.on", "a fault happens at a time: give at_s")
        takes = FAULT_TAKES[action]
        for key in FAULT_FIELDS & (set(e) - takes):
            self.fail(f"{path}.{key}", f"{action} takes no {key} (it takes {', '.join(sorted(takes)) or 'none'})")
        if action in ("kill", "freeze"):
            process = self.choice(e, path, "process", None, PROCESSES)
            if process == "recorder" and "vehicles" in e:
                self.fail(f"{path}.vehicles", "the recorder is one process: give no vehicles")
            if process != "recorder" and "vehicles" not in e:
                self.fail(f"{path}.vehicles", f"required: whose {process} to {action}")
            for_s = self.number(e, path, "for_s", None, hi=MAX_FREEZE_S, positive=True) if action == "freeze" else None
            return Fault(process=process, for_s=for_s)
        if "vehicles" not in e:
            self.fail(f"{path}.vehicles", f"required: which vehicles the {action} strikes")
        for_s = self.number(e, path, "for_s", positive=True) if "for_s" in e else None
        if action == "battery":
            return Fault(level=self.number(e, path, "level_percent", None, 0.0, 100.0) / 100.0)
        if action == "gps_loss":
            return Fault(for_s=for_s)
        drop = self.number(e, path, "drop_percent", 0.0, 0.0, 100.0) / 100.0
        delay = self.number(e, path, "delay_ms", 0.0, 0.0, 60_000.0)
        if drop == 0.0 and delay == 0.0:
            self.fail(path, f"a {action} fault needs drop_percent > 0 or delay_ms > 0")
        return Fault(for_s=for_s, drop=drop, delay_ms=delay)


def formation(kind: str, count: int, center: Point, spacing: float, radius: float, heading: float) -> list[Point]:
    """Positions of ``count`` vehicles in a layout around ``center``.

    grid: rows of ceil(sqrt(count)); line: along ``heading`` (0 = north, 90 = east); circle: of ``radius``.
    """
    if kind == "circle":
        angles = [2 * portable.PI * i / count for i in range(count)]
        return [(center[0] + radius * portable.cos(a), center[1] + radius * portable.sin(a)) for a in angles]
    if kind == "line":
        offsets = [(i - (count - 1) / 2) * spacing for i in range(count)]
        c, s = portable.cos(heading), portable.sin(heading)
        return [(center[0] + o * c, center[1] + o * s) for o in offsets]
    cols = math.ceil(math.sqrt(count))
    rows = math.ceil(count / cols)
    return [
        (center[0] + (i // cols - (rows - 1) / 2) * spacing, center[1] + (i % cols - (cols - 1) / 2) * spacing)
        for i in range(count)
    ]


def random_layout(count: int, seed: int, half: Point, spacing: float) -> list[Point]:
    """``count`` points uniform in [-half, half] (north, east), each ``spacing`` m or more from
    those before it (drawn again until it is). numpy's generator: the same points on any machine."""
    rng = np.random.default_rng(seed)
    chosen: list[Point] = []
    while len(chosen) < count:
        n, e = (float(x) for x in rng.uniform((-half[0], -half[1]), half))
        if all(portable.hypot(n - p[0], e - p[1]) >= spacing for p in chosen):
            chosen.append((n, e))
    return chosen


def _index(value: Any) -> bool:
    """An integer that is not a boolean (TOML's true is no vehicle index)."""
    return isinstance(value, int) and not isinstance(value, bool)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _key_lines(text: str) -> dict[str, int]:
    """Line number of every ``key =`` in the file, by dotted path (``vehicles[2].payload_kg``)."""
    lines: dict[str, int] = {}
    table, counters = "", dict[str, int]()
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if m := re.fullmatch(r"\[\[\s*([\w.]+)\s*\]\]", line):
            name = m.group(1)
            counters[name] = counters.get(name, -1) + 1
            table = f"{name}[{counters[name]}]"
            lines.setdefault(table, number)
        elif m := re.fullmatch(r"\[\s*([\w.]+)\s*\]", line):
            table = m.group(1)
            lines.setdefault(table, number)
        elif m := re.match(r"([\w-]+)\s*=", line):
            lines.setdefault(_join(table, m.group(1)), number)
    return lines
