"""What ``swarm run`` starts: the processes of a scenario, declaratively (ports, arguments, logs).

One recorder, one agent process per vehicle and one vehicle process per vehicle; or, with a
group size K, K vehicles per vehicle process and their K agents per agent process. Each vehicle's home is
its start position (the scenario frame's origin moved north/east); the agent and the vehicle
talk MAVLink over a pair of free loopback UDP ports; everyone joins the harness's Zenoh router.
"""

from __future__ import annotations

import dataclasses
import socket
import sys
from dataclasses import dataclass
from pathlib import Path

from agents.companion.config import AgentConfig, AgentProcessConfig, agent_config
from agents.policies.policy import policy_file
from agents.scenario import Scenario
from contracts import __version__
from contracts.argv import write_group
from contracts.errors import ConfigError
from contracts.geo import Home
from harness.recording.recorder import RecorderConfig
from harness.recording.run_facts import METADATA_NAME, RunFacts
from harness.run.fault_plan import VEHICLE_FAULTS, plan_of, radio_faults
from harness.run.firmware import PHYSICS_UP, FirmwareBinaries, FirmwareVehicle, firmware_vehicles
from harness.run.grouping import Grouping, choose, usable_cores
from harness.run.hosts import Host, Hosts
from harness.run.ports import free_port, free_ports
from harness.run.px4_sitl import HIL_UP, SIH, Px4Sitl
from harness.run.supervise import ProcessSpec
from vehicles.config import VehicleOptions, VehicleProcessConfig
from vehicles.dynamics.options import DisturbanceOptions

PYTHON = sys.executable
PEER_LISTEN = "tcp/127.0.0.1:0"
"""Where the agent of an autopilot listens as a Zenoh peer (any free port; the router tells the
others), so that it keeps hearing the other autopilots' agents if the harness dies. The agents of
emulated vehicles stay clients of the router: they stop with the harness anyway, and a full mesh
of 50 peers on one machine costs what the machine has (docs/benchmarks.md)."""


@dataclass(frozen=True)
class Links:
    """The UDP addresses of one vehicle/agent pair (loopback, unless a hosts file spreads them)."""

    vehicle_port: int
    agent_port: int
    vehicle_host: str = "127.0.0.1"
    agent_host: str = "127.0.0.1"

    @property
    def vehicle(self) -> tuple[str, int]:
        return self.vehicle_host, self.vehicle_port

    @property
    def agent(self) -> tuple[str, int]:
        return self.agent_host, self.agent_port


@dataclass(frozen=True)
class Plan:
    """Everything needed to start one run of a scenario."""

    scenario: Scenario
    run_id: str
    endpoint: str
    seed: int
    realtime: bool
    out: Path
    scenario_file: Path
    logs: Path
    links: tuple[Links, ...]
    epoch_ns: int = 0
    """Wall-clock time of the run's t = 0 (real time only: every process stamps against it)."""
    tick_timeout_s: float = 30.0
    """Longest the harness waits for the acknowledgements of one tick before it gives up."""
    grouping: Grouping = Grouping(1, "a process each")
    """Vehicles served by one vehicle process, and agents by one agent process, and why."""
    policy_source: Path | None = None
    """The actor file the agents run instead of the one the scenario's policy names (a
    recording's attachment, on a re-run); the recording still names the scenario's policy."""
    hosts: Hosts | None = None
    """Which machines run which processes (``harness.run.hosts``); None: all on this one."""
    firmware: tuple[FirmwareVehicle, ...] = ()
    """The vehicles that are firmware the run starts on the identified model (``harness.run.firmware``);
    their specs in ``scenario`` carry the URL of their firmware."""

    def host(self, role: str, ids: tuple[int, ...]) -> Host | None:
        """The other machine that runs the process of ``role`` ``ids``, or None for this one."""
        if self.hosts is None:
            return None
        h = self.hosts.host_of(role, ids[0])
        return None if h is self.hosts.harness else h

    def bus_for(self, role: str, ids: tuple[int, ...]) -> str:
        """The router the process connects to: its own host's."""
        h = self.host(role, ids)
        return self.endpoint if h is None else h.local_endpoint

    @property
    def period_s(self) -> float:
        return 1.0 / self.scenario.agents.decision_hz

    def facts(self) -> RunFacts:
        """The deterministic facts of the run (the same in every run of this scenario and seed)."""
        s = self.scenario
        return RunFacts(
            scenario=s.name,
            seed=self.seed,
            clock="realtime" if self.realtime else "lockstep",
            software_version=__version__,
            period_s=self.period_s,
            duration_s=s.duration_s,
            group_size=self.group_size,
            vehicles=len(s.vehicles),
            policy=s.agents.policy,
            run_id=self.run_id,
        )

    def metadata(self) -> dict[str, dict[str, str]]:
        """The metadata records the recorder writes at the start."""
        return {METADATA_NAME: self.facts().to_metadata()}

    @property
    def policy(self) -> str:
        """What the agents are told to run: ``policy_source`` if given, else the scenario's spec."""
        return self.scenario.agents.policy if self.policy_source is None else str(self.policy_source)

    def recorder(self) -> ProcessSpec:
        attach = [f"scenario.toml={self.scenario_file}"]
        policy = policy_file(self.policy)
        if policy is not None:
            attach.append(f"policy/{policy.name}={policy}")
        config = RecorderConfig(
            bus=self.endpoint,
            run=self.run_id,
            out=self.out,
            goal_radius_m=self.scenario.goal_radius_m,
            members=len(self.scenario.vehicles),
            metadata=self.metadata(),
            attach=tuple(attach),
            exit_with_parent=True,
        )
        return ProcessSpec(
            "recorder", (PYTHON, "-m", "harness.recording.recorder", *config.to_argv()), self.logs / "recorder.log"
        )

    @property
    def group_size(self) -> int:
        """Vehicles per vehicle process (and agents per agent process); 1: a process each."""
        return self.grouping.size

    def groups(self) -> list[tuple[int, ...]]:
        """Vehicle indices by process: ``group_size`` consecutive vehicles (and their agents) each."""
        n, k = len(self.scenario.vehicles), self.group_size
        return [tuple(range(a, min(a + k, n))) for a in range(0, n, k)]

    def agents(self, ids: tuple[int, ...]) -> ProcessSpec:
        """The process of the agents ``ids``. The agent of an autopilot outlives the harness: it
        flies its vehicle on to its target (and leaves it safe when stopped) if the harness dies."""
        members = [self.agent_config(i) for i in ids]
        config = AgentProcessConfig(
            agent=members[0], exit_with_parent=not self.external(ids), group=self._group("agent", ids, members)
        )
        return self._spec("agent", ids, ("agents", *config.to_argv()))

    def external(self, ids: tuple[int, ...]) -> bool:
        """Whether the vehicles ``ids`` (one) are autopilots: at a URL, or firmware the harness starts
        beside its physics (``firmware_processes``), never an emulated vehicle process."""
        return any(self.scenario.vehicles[i].external for i in ids)

    def emulated_groups(self) -> list[tuple[int, ...]]:
        """The groups whose vehicles the harness starts."""
        return [ids for ids in self.groups() if not self.external(ids)]

    def vehicles(self, ids: tuple[int, ...]) -> ProcessSpec:
        """The process of the vehicles ``ids``."""
        members = [self.vehicle_options(i) for i in ids]
        config = VehicleProcessConfig(
            vehicle=members[0],
            bus=self.bus_for("vehicle", ids),
            run=self.run_id,
            lockstep_s=None if self.realtime else self.period_s,
            epoch_ns=self.epoch_ns if self.realtime else 0,
            exit_with_parent=True,
            group=self._group("vehicle", ids, members),
        )
        return self._spec("vehicle", ids, ("vehicles", *config.to_argv()))

    def _group(self, role: str, ids: tuple[int, ...], members: list) -> Path | None:
        """The group file of a process serving several members, or None for one."""
        if len(ids) == 1:
            return None
        path = self.logs / f"{role}s_{ids[0]}-{ids[-1]}.json"
        write_group(path, members)
        return path

    def _spec(self, role: str, ids: tuple[int, ...], module_argv: tuple[str, ...]) -> ProcessSpec:
        name = process_name(role, ids)
        return ProcessSpec(name, (PYTHON, "-m", *module_argv), self.logs / (name.replace("/", "_") + ".log"))

    def process_of(self, role: str, i: int) -> tuple[str, tuple[int, ...]]:
        """The process that serves ``role`` (vehicle or agent) ``i``: its name and every member."""
        ids = next(ids for ids in self.groups() if i in ids)
        return process_name(role, ids), ids

    def agent_config(self, i: int) -> AgentConfig:
        link = self.links[i]
        return agent_config(
            self.scenario,
            i,
            self.policy,
            bus=self.bus_for("agent", (i,)),
            run=self.run_id,
            realtime=self.realtime,
            epoch_ns=self.epoch_ns if self.realtime else 0,
            bind=link.agent,
            vehicle=link.vehicle,
            listen=PEER_LISTEN if self.external((i,)) else "",
            radio=radio_faults(self.scenario, i) if self.realtime else (),
        )

    def vehicle_options(self, i: int) -> VehicleOptions:
        s, v, link = self.scenario, self.scenario.vehicles[i], self.links[i]
        e = s.environment
        lat, lon, alt = e.origin.to_global(v.start[0], v.start[1], 0.0)
        return VehicleOptions(
            id=i,
            persona=v.persona,
            bind=link.vehicle,
            target=link.agent,
            home=Home(lat, lon, alt),
            payload_kg=v.payload_kg,
            offset_ne=(v.start[0], v.start[1]),
            disturbance=self.disturbance(i),
            faults=plan_of(s, i),
            signing_key=s.agents.signing_key,
        )

    def disturbance(self, i: int) -> DisturbanceOptions:
        """Vehicle i's wind and noise: the environment's, drawn from its own seed."""
        e = self.scenario.environment
        return DisturbanceOptions(
            wind_ned=e.wind_ned,
            gust_mps=e.gust_std_mps,
            position_noise_m=e.position_noise_m,
            velocity_noise_mps=e.velocity_noise_mps,
            seed=self.seed + i,
        )

    def firmware_processes(self, fw: FirmwareVehicle) -> tuple[tuple[ProcessSpec, str], ...]:
        """The processes of one firmware vehicle in start order, each with the line it logs once
        it is up: the physics, then the firmware; PX4 on SIH alone (SIH is inside it)."""
        v = self.scenario.vehicles[fw.index]
        home = self.scenario.environment.origin.to_global(v.start[0], v.start[1], 0.0)
        workdir = self.logs / f"firmware_{fw.index}"
        log = self.logs / f"physics_{fw.index}.log"
        if isinstance(fw, Px4Sitl) and fw.physics == SIH:
            return ((fw.process(home, workdir), fw.up_line),)
        if isinstance(fw, Px4Sitl):
            physics = fw.hil_physics(home, self._physics_options(fw.index), log)
            return (physics, HIL_UP), (fw.process(home, workdir), fw.up_line)
        physics = fw.physics(self._physics_options(fw.index), log)
        return (physics, PHYSICS_UP), (fw.firmware(home, workdir, lockstep=not self.realtime), fw.up_line)

    def _physics_options(self, index: int) -> list[str]:
        """A firmware physics' flags: the vehicle's payload and disturbances, its place in the run,
        and on the run's clock the tick it holds the firmware at."""
        v = self.scenario.vehicles[index]
        options = [
            f"--payload={v.payload_kg!r}",
            *self.disturbance(index).to_argv(),
            f"--bus={self.endpoint}",
            f"--run={self.run_id}",
            f"--id={index}",
            f"--epoch-ns={self.epoch_ns}",
            f"--offset={v.start[0]!r},{v.start[1]!r}",
        ]
        if not self.realtime:
            options.append(f"--lockstep={self.period_s!r}")
        return options


def process_name(role: str, ids: tuple[int, ...]) -> str:
    """``agent/3``, or ``agents/0-24`` for a group."""
    return f"{role}/{ids[0]}" if len(ids) == 1 else f"{role}s/{ids[0]}-{ids[-1]}"


def member_names(name: str) -> list[str]:
    """The members a process serves, by their own names: ``agents/0-2`` -> ``agent/0``, ``agent/1``,
    ``agent/2``; any other name is its own. A recording names members, not processes, so that it is
    the same whatever the grouping."""
    role, _, span = name.partition("/")
    first, dash, last = span.partition("-")
    if not (dash and role.endswith("s") and first.isdigit() and last.isdigit()):
        return [name]
    return [f"{role[:-1]}/{i}" for i in range(int(first), int(last) + 1)]


def make_plan(
    scenario: Scenario,
    scenario_file: Path,
    out: Path,
    run_id: str,
    seed: int | None = None,
    realtime: bool | None = None,
    logs: Path | None = None,
    epoch_ns: int = 0,
    group_size: int | None = 1,
    policy_source: Path | None = None,
    hosts: Hosts | None = None,
    firmware: FirmwareBinaries | None = None,
    cores: int | None = None,
) -> Plan:
    """Choose ports and fill in the defaults (seed and clock from the scenario); ``group_size``
    None: chosen for ``cores`` (default: this machine's; ``harness.run.grouping``); ``firmware``:
    that of the vehicles that name none (``$ARDUPILOT_SITL``, ``$PX4_SITL``)."""
    realtime = scenario.clock == "realtime" if realtime is None else realtime
    external = [v.index for v in scenario.vehicles if v.mavlink is not None]
    if external and not realtime:
        raise ConfigError(
            f"vehicles[{external[0]}] is an autopilot (mavlink = ...): a run with one is on the wall "
            "clock, never in lockstep"
        )
    in_vehicles = [
        e for e in scenario.faults if e.action in VEHICLE_FAULTS or (e.fault and e.fault.process == "vehicle")
    ]
    for e in in_vehicles:
        struck = [i for i in e.vehicles if scenario.vehicles[i].external]
        if struck:
            raise ConfigError(
                f"vehicles[{struck[0]}] is an autopilot at a URL: the harness cannot play {e.action} in it "
                "(it runs no vehicle process there)"
            )
    grouping = _grouping(scenario, realtime, hosts, group_size, cores)
    if hosts is not None:
        hosts.check(len(scenario.vehicles))
        if grouping.size != 1:
            raise ConfigError("a run across hosts serves one vehicle (and one agent) per process: no --group")
        remote = [e for e in scenario.faults if e.fault and e.fault.process in ("vehicle", "agent")]
        for e in remote:
            role = e.fault.process if e.fault else ""
            if any(hosts.host_of(role, i) is not hosts.harness for i in e.vehicles):
                raise ConfigError(f"a {e.action} of a process on another host is not played yet (docs/hosts.md)")
    started_firmware = _firmware(scenario, firmware or FirmwareBinaries(), hosts)
    if started_firmware:
        urls = {fw.index: fw.url for fw in started_firmware}
        specs = tuple(
            dataclasses.replace(v, mavlink=urls[v.index]) if v.index in urls else v for v in scenario.vehicles
        )
        scenario = dataclasses.replace(scenario, vehicles=specs)
    links = _links(len(scenario.vehicles), hosts)
    logs = logs if logs is not None else out.with_suffix(".logs")
    logs.mkdir(parents=True, exist_ok=True)
    return Plan(
        scenario=scenario,
        run_id=run_id,
        endpoint=f"tcp/127.0.0.1:{free_port()}" if hosts is None else hosts.harness.local_endpoint,
        seed=scenario.seed if seed is None else seed,
        realtime=realtime,
        out=out,
        scenario_file=scenario_file,
        logs=logs,
        links=links,
        epoch_ns=epoch_ns,
        grouping=grouping,
        policy_source=policy_source,
        hosts=hosts,
        firmware=started_firmware,
    )


def _grouping(scenario: Scenario, realtime: bool, hosts: Hosts | None, size: int | None, cores: int | None) -> Grouping:
    """The group size asked for (checked), or the one ``grouping.choose`` picks (``size`` None)."""
    if any(v.firmware is not None for v in scenario.vehicles):
        cannot: str | None = "a run with firmware vehicles serves one vehicle (and one agent) per process"
    elif realtime:
        cannot = "a run on the wall clock serves one vehicle (and one agent) per process"
    elif hosts is not None:
        cannot = "a run across hosts serves one vehicle (and one agent) per process"
    else:
        cannot = None
    if size is None:
        struck = any(e.fault and e.fault.process in ("vehicle", "agent") for e in scenario.faults)
        if cannot is None and struck:  # --group K still may: docs/faults.md
            cannot = "the timeline kills or freezes processes, and a group's would take all its members"
        return choose(len(scenario.vehicles), cores or usable_cores(), cannot)
    if size < 1:
        raise ConfigError(f"group size must be >= 1, got {size}")
    if cannot is not None and size != 1:
        raise ConfigError(f"{cannot}: no --group {size}")
    return Grouping(size, "a process each: --group 1" if size == 1 else f"grouped by {size}: --group {size}")


def _firmware(scenario: Scenario, binaries: FirmwareBinaries, hosts: Hosts | None) -> tuple[FirmwareVehicle, ...]:
    """The scenario's firmware vehicles, each with its binary and SITL instance."""
    kinds = {v.index: v.firmware for v in scenario.vehicles if v.firmware is not None}
    if kinds and hosts is not None:
        raise ConfigError("firmware vehicles run on the harness's machine: no hosts file")
    paths = {v.index: v.firmware_path for v in scenario.vehicles}
    physics = {v.index: v.physics for v in scenario.vehicles if v.physics is not None}
    return firmware_vehicles(kinds, paths, binaries, physics) if kinds else ()


def _links(n: int, hosts: Hosts | None) -> tuple[Links, ...]:
    """Each pair's UDP addresses: free loopback ports; across hosts, each process at its host's
    address, on the harness's machine free ports, elsewhere ``udp_base + 2 i`` (+1 the agent's)."""
    udp = free_ports(2 * n, socket.SOCK_DGRAM)
    if hosts is None:
        return tuple(Links(udp[2 * i], udp[2 * i + 1]) for i in range(n))
    out = []
    for i in range(n):
        v, a = hosts.host_of("vehicle", i), hosts.host_of("agent", i)
        v_port = udp[2 * i] if v is hosts.harness else v.udp_base + 2 * i
        a_port = udp[2 * i + 1] if a is hosts.harness else a.udp_base + 2 * i + 1
        out.append(Links(v_port, a_port, v.address, a.address))
    return tuple(out)
