"""What ``swarm run`` starts: the processes of a scenario, declaratively (ports, arguments, logs).

One recorder, one agent per vehicle, one vehicle process per vehicle. Each vehicle's home is
its start position (the scenario frame's origin moved north/east); the agent and the vehicle
talk MAVLink over a pair of free loopback UDP ports; everyone joins the harness's Zenoh router.
"""

from __future__ import annotations

import json
import socket
import sys
from dataclasses import dataclass
from pathlib import Path

from harness import __version__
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

    @property
    def period_s(self) -> float:
        return 1.0 / self.scenario.agents.decision_hz

    def metadata(self) -> dict[str, dict[str, str]]:
        """The deterministic facts of the run (the same in every run of this scenario and seed)."""
        s = self.scenario
        clock = "realtime" if self.realtime else "lockstep"
        return {"run": {"scenario": s.name, "seed": str(self.seed), "clock": clock, "software_version": __version__,
                        "period_s": repr(self.period_s),
                        "vehicles": str(len(s.vehicles)), "policy": s.agents.policy, "run_id": self.run_id}}

    def recorder(self) -> ProcessSpec:
        argv = [PYTHON, "-m", "harness.recorder", "--bus", self.endpoint, "--run", self.run_id, "--out", str(self.out),
                "--goal-radius", repr(self.scenario.goal_radius_m), "--metadata", json.dumps(self.metadata()),
                "--attach", f"scenario.toml={self.scenario_file}"]
        policy = self.scenario.agents.policy
        if not policy.startswith("builtin:"):
            argv += ["--attach", f"policy/{Path(policy).name}={policy}"]
        return ProcessSpec("recorder", tuple(argv), self.logs / "recorder.log")

    def agent(self, i: int) -> ProcessSpec:
        s, a, link = self.scenario, self.scenario.agents, self.links[i]
        o = s.environment.origin
        argv = [PYTHON, "-m", "agents", "--id", str(i), "--bus", self.endpoint, "--run", self.run_id,
                "--bind", f"127.0.0.1:{link.agent_port}", "--vehicle", f"127.0.0.1:{link.vehicle_port}",
                f"--origin={o.lat_deg!r},{o.lon_deg!r},{o.alt_m!r}", "--altitude", repr(s.environment.altitude_m),
                "--policy", a.policy, "--max-speed", repr(a.max_speed), "--observation-range",
                repr(a.observation_range_m), "--neighbours", str(a.neighbours), "--decision-hz", repr(a.decision_hz)]
        if self.realtime:
            argv += ["--realtime", "--epoch-ns", str(self.epoch_ns)]
        return ProcessSpec(f"agent/{i}", tuple(argv), self.logs / f"agent_{i}.log")

    def vehicle(self, i: int) -> ProcessSpec:
        s, v, link = self.scenario, self.scenario.vehicles[i], self.links[i]
        lat, lon, alt = s.environment.origin.to_global(v.start[0], v.start[1], 0.0)
        argv = [PYTHON, "-m", "vehicles", "--id", str(i), "--persona", v.persona,
                "--bind", f"127.0.0.1:{link.vehicle_port}", "--target", f"127.0.0.1:{link.agent_port}",
                f"--home={lat!r},{lon!r},{alt!r}", "--payload", repr(v.payload_kg), "--seed", str(self.seed + i),
                "--bus", self.endpoint, "--run", self.run_id, f"--offset={v.start[0]!r},{v.start[1]!r}"]
        argv += ["--epoch-ns", str(self.epoch_ns)] if self.realtime else ["--lockstep", repr(self.period_s)]
        return ProcessSpec(f"vehicle/{i}", tuple(argv), self.logs / f"vehicle_{i}.log")


def make_plan(scenario: Scenario, scenario_file: Path, out: Path, run_id: str, seed: int | None = None,
              realtime: bool | None = None, logs: Path | None = None, epoch_ns: int = 0) -> Plan:
    """Choose ports and fill in the defaults (seed and clock from the scenario)."""
    realtime = scenario.clock == "realtime" if realtime is None else realtime
    udp = free_ports(2 * len(scenario.vehicles), socket.SOCK_DGRAM)
    links = tuple(Links(udp[2 * i], udp[2 * i + 1]) for i in range(len(scenario.vehicles)))
    logs = logs if logs is not None else out.with_suffix(".logs")
    logs.mkdir(parents=True, exist_ok=True)
    return Plan(scenario=scenario, run_id=run_id, endpoint=f"tcp/127.0.0.1:{free_port()}",
                seed=scenario.seed if seed is None else seed, realtime=realtime, out=out,
                scenario_file=scenario_file, logs=logs, links=links, epoch_ns=epoch_ns)
