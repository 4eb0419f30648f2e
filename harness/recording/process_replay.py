"""Process replay: one agent fed its recorded inputs, its outputs compared with the recorded ones.

``swarm replay FILE --process agent --id N [--policy FILE]``, after openpilot's process replay.
The agent's own code (``agents.companion.agent.Agent``: the companion, the observation, the policy) runs
in this process on a stand-in link; the inputs are what agent N received in the recording, in
recorded order:

- its vehicle's telemetry: the datagrams of ``vehicle/N/mavlink/out``;
- its tick messages: ``agent/N/tick`` (target, events, the neighbours' states it heard).

Its outputs are compared, as ``swarm diff`` compares topics, with the recorded ones:
``agent/N/state`` (what it knew and commanded) and ``vehicle/N/mavlink/in`` (every frame it sent
its vehicle: commands, heartbeats, setpoints).

Lockstep recordings replay tick by tick, exactly as the agent ran: at tick k the telemetry of
t_k, then the tick message, then the decision; outputs are stamped t_k. A wall-clock recording
(with an emulated or a real autopilot) replays decision by decision, as the agent decides there:
after each telemetry datagram that brings a new LOCAL_POSITION_NED, with the newest tick message
stamped up to the recorded decision's time. Its states are stamped with the recorded decisions'
times; its datagrams are compared in order, not by time (the vehicle stamped them on arrival).

The replay is open loop: the recorded telemetry is replayed whatever the agent commands. With
another policy the outputs differ by design, and the report measures by how much.
"""

from __future__ import annotations

import dataclasses
import json
import re
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from agents.companion.agent import Agent
from agents.companion.autopilot_link import COMPONENT_ID
from agents.companion.config import agent_config
from contracts.errors import ConfigError
from contracts.messages import schema_for
from harness.recording.diff import DEFAULT_IGNORE, EXACT, DiffResult, Stream, Tolerance, diff_streams
from harness.recording.reader import Message, RecordedRun, Recording
from harness.recording.writer import McapWriter


class CapturedLink:
    """The agent's side of a MAVLink link that keeps what is sent (``take``) instead of sending."""

    def __init__(self, system_id: int, component_id: int) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._pending = bytearray()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self._pending += msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256

    def take(self) -> bytes:
        """Everything sent since the last ``take``: the datagram the agent would have sent."""
        data, self._pending = bytes(self._pending), bytearray()
        return data


@dataclass
class Replayed:
    """The outputs of a replayed agent and of the recording, by relative topic."""

    recorded: dict[str, Stream]
    replayed: dict[str, Stream]
    lockstep: bool

    def max_command_difference(self) -> float:
        """Largest |replayed - recorded| commanded velocity over the decisions, m/s."""
        (topic,) = [t for t in self.recorded if t.endswith("/state")]
        pairs = zip(self.recorded[topic], self.replayed[topic])
        gaps = [np.hypot(*np.subtract(json.loads(a)["command"], json.loads(b)["command"])) for (_, a), (_, b) in pairs]
        return float(max(gaps, default=0.0))


@dataclass
class ReplayedAgent:
    """An agent of a recording, on a link that keeps what it sends, and its run's clock."""

    agent: Agent
    link: CapturedLink
    lockstep: bool


def load_agent(rec: Recording, index: int, policy: str | None, scratch: Path) -> ReplayedAgent:
    """Agent ``index`` as the recording's scenario configured it (``policy``: another actor file
    or built-in instead of the recorded one)."""
    recorded = RecordedRun.of(rec)
    if not 0 <= index < len(recorded.scenario.vehicles):
        raise ConfigError(f"--id {index}: the recording has agents 0..{len(recorded.scenario.vehicles) - 1}")
    policy = recorded.policy(scratch) if policy is None else policy
    lockstep = recorded.facts.lockstep
    config = agent_config(recorded.scenario, index, policy, bus="replay", run="run", realtime=not lockstep)
    link = CapturedLink(config.system_id, COMPONENT_ID)
    return ReplayedAgent(Agent(config, link), link, lockstep)


def replay_agent(path: Path, index: int, policy: str | None = None) -> Replayed:
    """Run agent ``index`` of the recording ``path`` on its recorded inputs."""
    with Recording(path) as rec, tempfile.TemporaryDirectory(prefix="swarm-replay-") as tmp:
        replaying = load_agent(rec, index, policy, Path(tmp))
        lockstep = replaying.lockstep
        prefix = rec.run_prefix()
        topics = {
            "tick": f"agent/{index}/tick",
            "telemetry": f"vehicle/{index}/mavlink/out",
            "state": f"agent/{index}/state",
            "setpoints": f"vehicle/{index}/mavlink/in",
        }
        missing = [t for t in topics.values() if f"{prefix}/{t}" not in rec.topics and not t.endswith("/in")]
        if missing:
            raise ConfigError(f"{path}: no {', '.join(missing)}; nothing to replay agent {index} with")
        recorded: dict[str, Stream] = {topics["state"]: [], topics["setpoints"]: []}
        inputs = []
        peers = [t for t in rec.topics if re.fullmatch(rf"{re.escape(prefix)}/agent/\d+/state", t)]
        peer_states: dict[tuple[int, int], dict] = {}
        """Wall clock: every agent's states by (id, t_ns), for the ones a decision heard."""
        for m in rec.messages(sorted({*(f"{prefix}/{t}" for t in topics.values()), *(() if lockstep else peers)})):
            relative = m.topic.removeprefix(prefix + "/")
            if relative in recorded:
                recorded[relative].append((m.log_time_ns, m.data))
            if relative.startswith("agent/") and relative.endswith("/state"):
                peer_states[int(relative.split("/")[1]), m.log_time_ns] = m.json()
            if relative not in recorded:
                inputs.append(dataclasses.replace(m, topic=relative))
        steps = (
            _lockstep(replaying, inputs, topics)
            if lockstep
            else _wall_clock(replaying, inputs, recorded, topics, peer_states)
        )
        replayed: dict[str, Stream] = {topics["state"]: [], topics["setpoints"]: []}
        for t_ns, state, datagram in steps:
            replayed[topics["state"]].append((t_ns, state))
            if datagram:
                replayed[topics["setpoints"]].append((t_ns, datagram))
    if not lockstep:
        _in_order(recorded, replayed, topics["setpoints"])
    return Replayed(recorded, replayed, lockstep)


def _in_order(recorded: dict[str, Stream], replayed: dict[str, Stream], topic: str) -> None:
    """Wall clock: datagrams are compared by their order (the vehicle stamped them when its loop
    read them, up to a period after the decision), those after the vehicle's last recorded one
    not at all (it was stopped before it could record them): decisions after that time, and the
    replayed datagrams beyond the recorded count."""
    last = recorded[topic][-1][0] if recorded[topic] else -1
    replayed[topic] = [(t, data) for t, data in replayed[topic] if t <= last][: len(recorded[topic])]
    for streams in (recorded, replayed):
        streams[topic] = [(i, data) for i, (_, data) in enumerate(streams[topic])]


def _ingest(agent: Agent, datagram: bytes) -> None:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    for msg in parser.parse_buffer(datagram) or []:
        if msg.get_type() != "BAD_DATA":
            agent.companion.ingest(msg)


def _lockstep(
    replaying: ReplayedAgent, inputs: list[Message], topics: dict[str, str]
) -> Iterator[tuple[int, bytes, bytes]]:
    """Tick by tick: the telemetry of t_k (none recorded: the vehicle's datagram was empty), then
    the tick message of t_k and the decision."""
    agent = replaying.agent
    telemetry = {m.log_time_ns: m.data for m in inputs if m.topic == topics["telemetry"]}
    for m in inputs:
        if m.topic == topics["tick"]:
            if m.log_time_ns in telemetry:
                _ingest(agent, telemetry[m.log_time_ns])
            state = agent.decide(m.log_time_ns, m.json())
            yield m.log_time_ns, state, replaying.link.take()


@dataclass
class RecalledPeers:
    """The neighbours' states one recorded decision heard (its state's ``heard``: ids and times),
    and whether it still held for the swarm to start (its ``holding``)."""

    states: list[dict]
    holding: bool
    swarm_size: int

    def heard(self, own: dict, range_m: float, most: int) -> list[dict]:
        return self.states

    def flying(self) -> int:
        return 0 if self.holding else self.swarm_size


def _wall_clock(
    replaying: ReplayedAgent,
    inputs: list[Message],
    recorded: dict[str, Stream],
    topics: dict[str, str],
    peer_states: dict[tuple[int, int], dict],
) -> Iterator[tuple[int, bytes, bytes]]:
    """Decision by decision, as the agent decides on the wall clock: after each telemetry
    datagram with a new LOCAL_POSITION_NED, with the tick message that recorded decision used
    (its state's ``tick_ns``; which tick had arrived was a race on the wall clock) and the
    peers' states it heard (its ``heard``), stamped at the recorded decision's time."""
    agent = replaying.agent
    ticks = {m.log_time_ns: m for m in inputs if m.topic == topics["tick"]}
    states = [json.loads(data) for _, data in recorded[topics["state"]]]
    decisions = iter(
        [
            (s["t_ns"], int(s["tick_ns"]), [peer_states[j, t] for j, t in s.get("heard", [])], s.get("holding", False))
            for s in states
        ]
    )
    for m in inputs:
        if m.topic != topics["telemetry"]:
            continue
        before = agent.companion.state.time_ns
        _ingest(agent, m.data)
        if agent.companion.state.time_ns in (before, -1):
            continue
        decision = next(decisions, None)
        if decision is None:
            return
        t_ns, tick_ns, heard, holding = decision
        agent.peers = RecalledPeers(heard, holding, agent.config.swarm_size)
        tick = ticks.get(tick_ns)
        state = agent.decide(t_ns, tick.json() if tick is not None else None)
        yield t_ns, state, replaying.link.take()


def compare(
    replayed: Replayed, path: Path, tolerance: Tolerance = EXACT, ignore: tuple[str, ...] = DEFAULT_IGNORE
) -> DiffResult:
    """The recorded outputs (A) against the replayed ones (B)."""
    return diff_streams(replayed.recorded, replayed.replayed, path, Path("(replayed)"), tolerance, ignore)


def write_outputs(replayed: Replayed, out: Path, run_prefix: str) -> None:
    """The replayed outputs as a recording (topics under ``run_prefix``), for diff and plot."""
    with McapWriter(out) as rec:
        for topic, stream in replayed.replayed.items():
            rec.channel(f"{run_prefix}/{topic}", *schema_for(topic))
            for t_ns, data in stream:
                rec.write(f"{run_prefix}/{topic}", t_ns, data)
