"""The agent process's command line as typed configs: ``python -m agents``.

``AgentConfig`` is one agent; ``AgentProcessConfig`` is the process (one agent, or a group of
them in lockstep). The launcher and process replay fill them; the process reads them back with
``from_args`` (``contracts.argv``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

from agents import policies
from agents.companion.safety import fence_for
from agents.scenario.model import ON_END, Scenario
from contracts.argv import (
    ADDRESS,
    FAULTS,
    FLOAT,
    INT,
    PAIR,
    PATH,
    STR,
    SWITCH,
    URL,
    Address,
    ArgvConfig,
    Codec,
    nested,
    option,
    read_group,
)
from contracts.faults import FaultPlan, LinkFault
from contracts.geo import Home
from contracts.mavlink_url import MavlinkUrl
from vehicles.config import HOME


def _on_end(text: str) -> str:
    if text not in ON_END:
        raise argparse.ArgumentTypeError(f"expected one of {', '.join(ON_END)}, got {text!r}")
    return text


@dataclass(frozen=True)
class AgentConfig(ArgvConfig):
    """The companion computer of vehicle N."""

    PROG = "agent"

    id: int = option("--id", "vehicle index N (system id N+1)", INT, default=0)
    bus: str = option("--bus", "the Zenoh router (or a peer) to connect to, tcp/HOST:PORT", STR, default="")
    listen: str = option(
        "--listen",
        "be a Zenoh peer listening on this endpoint (tcp/HOST:PORT, port 0: any), so that peers "
        "keep hearing each other without the router; default: a client of --bus",
        STR,
        default="",
    )
    run: str = option("--run", "the run's key prefix swarm/RUN/", STR, default="run")
    bind: Address | None = option(
        "--bind", "HOST:PORT the telemetry arrives on (default 127.0.0.1:14540+N)", ADDRESS, default=None
    )
    vehicle: Address | None = option(
        "--vehicle", "the vehicle's HOST:PORT (default 127.0.0.1:14580+N)", ADDRESS, default=None
    )
    origin: Home = option("--origin", "LAT,LON,ALT of the scenario frame's origin", HOME, default_factory=Home)
    altitude_m: float = option("--altitude", "flight height above home, m", FLOAT, default=10.0)
    target: tuple[float, float] | None = option(
        "--target", "N,E: where to fly, m in the scenario frame (until the harness names another)", PAIR, default=None
    )
    start: tuple[float, float] | None = option(
        "--start",
        "N,E: where the vehicle should stand, m in the scenario frame; it is not armed farther away than "
        "--start-tolerance (for a vehicle the harness did not place)",
        PAIR,
        default=None,
    )
    start_tolerance_m: float = option("--start-tolerance", "m, with --start", FLOAT, default=5.0)
    policy: str = option("--policy", "builtin:NAME, bundled:NAME or a policy file", STR, default=policies.DEFAULT)
    faults: FaultPlan | None = option(
        "--faults",
        "wall clock: radio faults on the neighbour states sent and heard (a JSON FaultPlan's link list)",
        FAULTS,
        default=None,
    )
    signing_key: Path | None = option(
        "--signing-key", "sign every MAVLink frame with this key file and take only signed ones", PATH, default=None
    )
    max_speed: float = option("--max-speed", "m/s", FLOAT, default=1.0)
    observation_range_m: float = option("--observation-range", "m", FLOAT, default=50.0)
    neighbours: int = option("--neighbours", "k nearest neighbours observed", INT, default=2)
    decision_hz: float = option("--decision-hz", "decisions per second", FLOAT, default=10.0)
    realtime: bool = option("--realtime", "wall clock instead of the harness's lockstep ticks", SWITCH, default=False)
    mavlink: MavlinkUrl | None = option(
        "--mavlink",
        "the vehicle at a MAVLink URL (udpin://, udpout://, tcpin://, tcpout://HOST:PORT or serial://DEVICE[:BAUD]) "
        "instead of --bind/--vehicle: an autopilot the harness did not start; wall clock only",
        URL,
        default=None,
    )
    firmware_truth: bool = option(
        "--firmware-truth",
        "with --mavlink in lockstep: the vehicle is firmware on the run's physics (vehicles --backend "
        "ardupilot-json --lockstep), whose truth of a tick says that the firmware's telemetry of it is all sent",
        SWITCH,
        default=False,
    )
    record_link: bool = option(
        "--record-link",
        "with --mavlink: publish the link's raw MAVLink as vehicle/ID/mavlink/in and /out, for the recording",
        SWITCH,
        default=False,
    )
    vehicle_system_id: int | None = option(
        "--vehicle-system-id",
        "with --mavlink: the autopilot's system id (default: the first autopilot heard on the link)",
        INT,
        default=None,
    )
    swarm_size: int = option(
        "--swarm-size",
        "hover after the take-off until the swarm of this many agents (itself included) has started, "
        "or --start-wait passes, so that a swarm whose vehicles boot at their own pace starts "
        "together: on the wall clock until all are heard flying, in lockstep until a tick says "
        "swarm_started",
        INT,
        default=1,
    )
    start_wait_s: float = option("--start-wait", "longest hover for the swarm, s", FLOAT, default=180.0)
    on_end: str = option(
        "--on-end",
        "with --mavlink: leave the vehicle in a hold, then land, rtl or hold",
        Codec(_on_end, str),
        default="land",
    )
    fence_m: tuple[float, float] | None = option(
        "--fence",
        "HALF_N,HALF_E: a geofence of +-HALF m around the origin; setpoints that leave it are refused",
        PAIR,
        default=None,
    )
    max_altitude_m: float | None = option(
        "--max-altitude", "no climb above this height over home, m", FLOAT, default=None
    )
    speed_limit_mps: float | None = option(
        "--speed-limit", "no horizontal setpoint faster than this, m/s", FLOAT, default=None
    )
    epoch_ns: int = option(
        "--epoch-ns", "with --realtime: the run's t = 0 as Unix ns (states are stamped against it)", INT, default=0
    )
    tick_timeout_s: float = 60.0
    """Longest wait for the harness or the vehicle in lockstep before giving up (an orphan
    whose harness died must not wait forever)."""
    start_timeout_s: float = 600.0
    """Longest wait for the first tick: the whole swarm must start first."""

    def __post_init__(self) -> None:
        if not 0 <= self.id <= 253:
            raise ValueError(f"id must be in 0..253, got {self.id}")
        if not self.bus:
            raise ValueError("--bus is required: the run's Zenoh router")
        if not (self.max_speed > 0 and self.observation_range_m > 0 and self.decision_hz > 0):
            raise ValueError("max_speed, observation_range_m and decision_hz must be > 0")
        if self.neighbours < 0:
            raise ValueError("neighbours must be >= 0")
        if self.mavlink is not None and not self.realtime and not self.firmware_truth:
            raise ValueError(
                "--mavlink reaches an autopilot on the wall clock: it needs --realtime (or --firmware-truth)"
            )
        if self.record_link and self.mavlink is None:
            raise ValueError("--record-link records the link at --mavlink")
        if self.firmware_truth and (self.mavlink is None or self.realtime):
            raise ValueError("--firmware-truth is for firmware at --mavlink in lockstep")
        if self.swarm_size < 1 or self.start_wait_s < 0:
            raise ValueError("--swarm-size must be >= 1 and --start-wait >= 0")
        if self.fence_m is not None and min(self.fence_m) <= 0:
            raise ValueError("--fence half extents must be > 0")
        if any(x is not None and x <= 0 for x in (self.max_altitude_m, self.speed_limit_mps)):
            raise ValueError("--max-altitude and --speed-limit must be > 0")
        if self.vehicle_system_id is not None and (self.mavlink is None or not 1 <= self.vehicle_system_id <= 254):
            raise ValueError("--vehicle-system-id is 1..254, and only with --mavlink")

    @property
    def system_id(self) -> int:
        return self.id + 1

    @property
    def lockstep(self) -> bool:
        return not self.realtime

    @property
    def vehicle_system(self) -> int:
        """The vehicle's system id: its own for an emulated one (id + 1); for an autopilot at a
        URL the one given, or 0 for the first autopilot heard."""
        if self.mavlink is None:
            return self.system_id
        return self.vehicle_system_id or 0

    @property
    def telemetry_address(self) -> Address:
        """Where this agent receives its vehicle's MAVLink."""
        return self.bind if self.bind is not None else ("127.0.0.1", 14540 + self.id)

    @property
    def vehicle_address(self) -> Address:
        """Where its vehicle listens."""
        return self.vehicle if self.vehicle is not None else ("127.0.0.1", 14580 + self.id)


@dataclass(frozen=True)
class AgentProcessConfig(ArgvConfig):
    """An agent process: one agent, or a group of them in lockstep."""

    PROG = "python -m agents"

    agent: AgentConfig = nested(AgentConfig, lambda: AgentConfig(bus="tcp/127.0.0.1:7447"))
    exit_with_parent: bool = option(
        "--exit-with-parent", "get SIGTERM when the parent process dies", SWITCH, default=False
    )
    group: Path | None = option(
        "--group",
        "serve several agents in this process (lockstep): FILE is a JSON list "
        "of per-agent argument lists (AgentConfig.to_argv); the process's own --bus, "
        "--run and clock must match theirs",
        PATH,
        default=None,
    )

    scenario: Path | None = option(
        "--scenario",
        "fly agent --id of this scenario file without a harness (the field setup; implies --realtime): "
        "the file gives what the agent is (target, policy, limits, its vehicle's URL); the command line "
        "where it talks (--bus, --listen, --run, and --mavlink, which wins over the file's)",
        PATH,
        default=None,
    )

    def __post_init__(self) -> None:
        if self.scenario is not None and self.group is not None:
            raise ValueError("--scenario flies one agent; --group serves several in lockstep")
        if self.group is not None and self.agent.realtime:
            raise ValueError("--group is for lockstep runs (on the wall clock a process serves one agent)")

    def members(self) -> tuple[AgentConfig, ...]:
        """The agents it serves: ``agent``, or those of the group file; ``ConfigError`` if unreadable."""
        return (self.agent,) if self.group is None else read_group(self.group, AgentConfig)


def agent_config(
    scenario: Scenario,
    i: int,
    policy: str,
    *,
    bus: str,
    run: str,
    realtime: bool,
    epoch_ns: int = 0,
    bind: Address | None = None,
    vehicle: Address | None = None,
    listen: str = "",
    radio: tuple[LinkFault, ...] = (),
) -> AgentConfig:
    """Agent i of a scenario: what it is (from the scenario: its target, the swarm's policy and
    limits, its vehicle's URL and start if it is an autopilot) and where it talks (the rest);
    ``radio``: its radio's faults on the wall clock (in lockstep the harness's medium plays them)."""
    s, a, v = scenario, scenario.agents, scenario.vehicles[i]
    return AgentConfig(
        id=i,
        bus=bus,
        listen=listen,
        run=run,
        bind=None if v.external else bind,
        vehicle=None if v.external else vehicle,
        origin=s.environment.origin,
        altitude_m=s.environment.altitude_m,
        target=v.target,
        start=v.start if v.external else None,
        start_tolerance_m=s.safety.start_tolerance_m,
        policy=policy,
        max_speed=a.max_speed,
        observation_range_m=a.observation_range_m,
        neighbours=a.neighbours,
        decision_hz=a.decision_hz,
        realtime=realtime,
        mavlink=v.mavlink,
        firmware_truth=v.firmware is not None and not realtime,
        record_link=v.firmware is not None,
        vehicle_system_id=v.system_id,
        on_end=a.on_end,
        signing_key=a.signing_key,
        faults=FaultPlan(link=radio) if radio else None,
        swarm_size=len(s.vehicles),
        fence_m=fence_for(s.environment.size_m, s.safety.fence_margin_m),
        max_altitude_m=s.safety.max_altitude_m,
        speed_limit_mps=s.safety.max_speed_mps,
        epoch_ns=epoch_ns,
    )
