"""What ``swarm run`` starts: the processes of a scenario, declaratively (ports, arguments, logs).

One recorder, one agent process per vehicle and one vehicle process per vehicle; or, with a
group size K, K vehicles per vehicle process and their K agents per agent process. Each vehicle's home is
its start position (the scenario frame's origin moved north/east); the agent and the vehicle
talk MAVLink over a pair of free loopback UDP ports; everyone joins the harness's Zenoh router.
"""

from __future__ import annotations

import json
import socket
import sys
from dataclasses import dataclass
from pathlib import Path

from agents.policy import policy_file
from contracts import __version__
from contracts.errors import ConfigError
from harness.ports import free_port, free_ports
from harness.scenario import Scenario
from harness.supervise import ProcessSpec

PYTHON = sys.executable


@dataclass(frozen=True)
class Links:
    """Loopback ports of one vehicle/agent pair."""

    vehicle_port: int
    agent_port: int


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
    group_size: int = 1
    """Vehicles served by one vehicle process, and agents by one agent process (1: one each)."""
    policy_source: Path | None = None
    """The actor file the agents run instead of the one the scenario's policy names (a
    recording's attachment, on a re-run); the recording still names the scenario's policy."""

    @property
    def period_s(self) -> float:
        return 1.0 / self.scenario.agents.decision_hz

    def metadata(self) -> dict[str, dict[str, str]]:
        """The deterministic facts of the run (the same in every run of this scenario and seed)."""
        s = self.scenario
        clock = "realtime" if self.realtime else "lockstep"
        return {"run": {"scenario": s.name, "seed": str(self.seed), "clock": clock, "software_version": __version__,
                        "period_s": repr(self.period_s), "duration_s": repr(s.duration_s),
                        "group_size": str(self.group_size), "vehicles": str(len(s.vehicles)),
                        "policy": s.agents.policy, "run_id": self.run_id}}

    @property
    def policy(self) -> str:
        """What the agents are told to run: ``policy_source`` if given, else the scenario's spec."""
        return self.scenario.agents.policy if self.policy_source is None else str(self.policy_source)

    def recorder(self) -> ProcessSpec:
        argv = [PYTHON, "-m", "harness.recorder", "--exit-with-parent", "--bus", self.endpoint, "--run", self.run_id,
                "--out", str(self.out),
                "--goal-radius", repr(self.scenario.goal_radius_m), "--metadata", json.dumps(self.metadata()),
                "--attach", f"scenario.toml={self.scenario_file}"]
        policy = policy_file(self.policy)
        if policy is not None:
            argv += ["--attach", f"policy/{policy.name}={policy}"]
        return ProcessSpec("recorder", tuple(argv), self.logs / "recorder.log")

    def groups(self) -> list[tuple[int, ...]]:
        """Vehicle indices by process: ``group_size`` consecutive vehicles (and their agents) each."""
        n, k = len(self.scenario.vehicles), self.group_size
        return [tuple(range(a, min(a + k, n))) for a in range(0, n, k)]

    def agents(self, ids: tuple[int, ...]) -> ProcessSpec:
        """The process of the agents ``ids``."""
        common = [PYTHON, "-m", "agents", "--bus", self.endpoint, "--run", self.run_id, "--exit-with-parent"]
        if self.realtime:
            common += ["--realtime", "--epoch-ns", str(self.epoch_ns)]
        return self._spec("agent", ids, common, self._agent_args)

    def vehicles(self, ids: tuple[int, ...]) -> ProcessSpec:
        """The process of the vehicles ``ids``."""
        common = [PYTHON, "-m", "vehicles", "--bus", self.endpoint, "--run", self.run_id, "--exit-with-parent"]
        common += ["--epoch-ns", str(self.epoch_ns)] if self.realtime else ["--lockstep", repr(self.period_s)]
        return self._spec("vehicle", ids, common, self._vehicle_args)

    def _spec(self, role: str, ids: tuple[int, ...], common: list[str], member) -> ProcessSpec:
        if len(ids) == 1:
            name = f"{role}/{ids[0]}"
            argv = common + member(ids[0])
        else:
            name = f"{role}s/{ids[0]}-{ids[-1]}"
            group = self.logs / f"{role}s_{ids[0]}-{ids[-1]}.json"
            group.write_text(json.dumps([member(i) for i in ids], indent=1))
            argv = common + ["--group", str(group)]
        return ProcessSpec(name, tuple(argv), self.logs / (name.replace("/", "_") + ".log"))

    def _agent_args(self, i: int) -> list[str]:
        link = self.links[i]
        return agent_arguments(self.scenario, i, self.policy) + [
            "--bind", f"127.0.0.1:{link.agent_port}", "--vehicle", f"127.0.0.1:{link.vehicle_port}"]

    def _vehicle_args(self, i: int) -> list[str]:
        s, v, link = self.scenario, self.scenario.vehicles[i], self.links[i]
        e = s.environment
        lat, lon, alt = e.origin.to_global(v.start[0], v.start[1], 0.0)
        return ["--id", str(i), "--persona", v.persona, "--bind", f"127.0.0.1:{link.vehicle_port}",
                "--target", f"127.0.0.1:{link.agent_port}", f"--home={lat!r},{lon!r},{alt!r}",
                "--payload", repr(v.payload_kg), "--seed", str(self.seed + i),
                f"--offset={v.start[0]!r},{v.start[1]!r}",
                "--wind=" + ",".join(map(repr, e.wind_ned)), "--gust", repr(e.gust_std_mps),
                "--position-noise", repr(e.position_noise_m), "--velocity-noise", repr(e.velocity_noise_mps)]


def agent_arguments(scenario: Scenario, i: int, policy: str) -> list[str]:
    """Agent i's arguments (``python -m agents``) but for its ports and the bus: what it is."""
    s, a = scenario, scenario.agents
    o = s.environment.origin
    return ["--id", str(i), f"--origin={o.lat_deg!r},{o.lon_deg!r},{o.alt_m!r}", "--altitude",
            repr(s.environment.altitude_m), "--policy", policy, "--max-speed", repr(a.max_speed),
            "--observation-range", repr(a.observation_range_m), "--neighbours", str(a.neighbours),
            "--decision-hz", repr(a.decision_hz)]


def make_plan(scenario: Scenario, scenario_file: Path, out: Path, run_id: str, seed: int | None = None,
              realtime: bool | None = None, logs: Path | None = None, epoch_ns: int = 0, group_size: int = 1,
              policy_source: Path | None = None) -> Plan:
    """Choose ports and fill in the defaults (seed and clock from the scenario)."""
    realtime = scenario.clock == "realtime" if realtime is None else realtime
    if group_size < 1 or (realtime and group_size != 1):
        raise ConfigError(f"group size must be >= 1, and 1 on the wall clock; got {group_size}")
    udp = free_ports(2 * len(scenario.vehicles), socket.SOCK_DGRAM)
    links = tuple(Links(udp[2 * i], udp[2 * i + 1]) for i in range(len(scenario.vehicles)))
    logs = logs if logs is not None else out.with_suffix(".logs")
    logs.mkdir(parents=True, exist_ok=True)
    return Plan(scenario=scenario, run_id=run_id, endpoint=f"tcp/127.0.0.1:{free_port()}",
                seed=scenario.seed if seed is None else seed, realtime=realtime, out=out,
                scenario_file=scenario_file, logs=logs, links=links, epoch_ns=epoch_ns, group_size=group_size,
                policy_source=policy_source)
