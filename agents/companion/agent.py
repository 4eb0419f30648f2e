"""The agent: the companion computer's logic for vehicle i, without the process around it.

Each decision it takes its own state from the vehicle's MAVLink telemetry and the states its
neighbours published at the previous tick, keeps the nearest within its observation range (its
policy's k, or all it hears for an actor's shield: ``Agent.slots``), runs its policy, checks the
command against the safety limits and sends it as a velocity setpoint. ``agents.companion.process``
runs it against the bus and a MAVLink link; process replay (``harness.recording.process_replay``)
runs it against a recording.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from agents.companion.autopilot_link import Companion, Phase
from agents.companion.config import AgentConfig
from agents.companion.neighbours import HEARD, Peers
from agents.companion.safety import MAX_ALTITUDE, Limits
from agents.policies.policy import Policy, load_policy, observation_slots
from contracts import portable
from contracts.messages import DROP_PAYLOAD, SWARM_STARTED, canonical_json, event
from contracts.observation import Observation, observe


@dataclass(frozen=True)
class Ask:
    """What one decision asks its agent's policy, if anything (``flying``)."""

    position: np.ndarray | None
    """(2,) its north/east position, m; None before its vehicle reported one."""
    neighbours: list[dict] | None
    """The states it hears (``agents.companion.neighbours``), any number; None when it is not
    flying (the policy is not asked)."""
    heard: list[list[int]] | None
    """On the wall clock: ``[id, t_ns]`` of each state heard (for its state message); None in
    lockstep and when not flying."""

    @property
    def flying(self) -> bool:
        return self.neighbours is not None


def act_together(asks: list[tuple[Agent, Ask]]) -> list[np.ndarray]:
    """The policies' (2,) velocities for ``asks`` (each flying), in order: the asks of agents with one
    ``batch_key`` go through their policy as one batch. A row's velocity has the same bits in any
    batch (``observe``, the actor and its shield compute row by row; ``tests/test_agents.py``)."""
    out: dict[int, np.ndarray] = {}
    batches: dict[tuple[int, int, float], list[int]] = {}
    for row, (agent, _) in enumerate(asks):
        batches.setdefault(agent.batch_key, []).append(row)
    for rows in batches.values():
        policy = asks[rows[0]][0].policy
        out.update(zip(rows, policy.act(_observations([asks[r] for r in rows]))))
    return [out[row] for row in range(len(asks))]


def warm_up(policy: Policy, config: AgentConfig) -> None:
    """Ask ``policy`` once as a flying agent with a neighbour in range: whatever it compiles or
    loads at its first use (the shield's ufuncs, RVO2) is then loaded before the first tick, not
    inside it (a tick that compiles a ufunc waits 0.1-0.3 s of CPU)."""
    near = np.array([[[1.0, 1.0]]])
    obs = observe(
        np.zeros((1, 2)),
        np.ones((1, 2)),
        np.full((1, 2), 10.0),
        near,
        -near,
        np.ones((1, 1)),
        np.ones((1, 1), dtype=bool),
        observation_slots(policy, config.neighbours),
        config.observation_range_m,
    )
    policy.act(obs)


def _observations(asks: list[tuple[Agent, Ask]]) -> Observation:
    """The observations of B agents that share a ``batch_key``; their neighbours padded to the
    most any of them hears (padding is never observed)."""
    first = asks[0][0]
    b, m = len(asks), max(1, *(len(a.neighbours or ()) for _, a in asks))
    pos, vel, rem = np.zeros((b, m, 2)), np.zeros((b, m, 2)), np.zeros((b, m))
    valid = np.zeros((b, m), dtype=bool)
    for row, (_, ask) in enumerate(asks):
        for j, n in enumerate(ask.neighbours or ()):
            pos[row, j], vel[row, j], rem[row, j], valid[row, j] = n["position"], n["velocity"], n["remaining_m"], True
    return observe(
        np.array([ask.position for _, ask in asks]),
        np.array([agent.companion.state.velocity[:2] for agent, _ in asks]),
        np.array([agent.target for agent, _ in asks]),
        pos,
        vel,
        rem,
        valid,
        first.slots,
        first.config.observation_range_m,
    )


class FrameSink(Protocol):
    """Where an agent's MAVLink goes: a UDP link, or a recording's stand-in in process replay."""

    mav: mavlink.MAVLink
    """The codec of this end (its system and component ids, its sequence numbers)."""

    def send(self, msg: mavlink.MAVLink_message) -> None: ...


class Agent:
    """The decisions of agent i, on a link it is given: it takes its vehicle's telemetry
    (``companion.ingest``), and ``decide`` queues MAVLink on ``link`` and returns the state
    message. No bus and no socket of its own, so process replay runs the same code."""

    def __init__(self, config: AgentConfig, link: FrameSink, policy: Policy | None = None) -> None:
        self.config = config
        self.policy = policy if policy is not None else load_policy(config.policy, config.max_speed)
        self.slots = observation_slots(self.policy, config.neighbours)
        """The neighbour slots it observes: its k, or more for an actor whose shield considers more."""
        self.link = link
        self.companion = Companion(
            link.mav,
            config.vehicle_system,
            config.origin,
            config.altitude_m,
            1.0 / config.decision_hz,
            config.max_altitude_m,
        )
        self.target = np.zeros(2) if config.target is None else np.array(config.target, dtype=float)
        self.limits = Limits(config.fence_m, config.speed_limit_mps)
        if config.start is not None:
            self.companion.arm_check = self._at_start
        self.peers: Peers | None = None
        """On the wall clock: the peers heard on the bus (their states, not the tick's, are the
        neighbours); None in lockstep, where the tick message brings them."""
        self.events: list[dict] = []
        """Events of the decisions so far not yet taken by the caller (``take_events``)."""
        self._binding: set[str] = set()
        self._flying_since_ns: int | None = None
        self._released = config.swarm_size <= 1
        """Whether the swarm has started (see ``_holding``)."""
        self._phase = self.companion.phase
        self._events_done_ns = -1
        """The tick whose one-shot events were acted on: on the wall clock a tick is the input of
        every decision until the next one arrives, and its events must count once."""

    def decide(self, now_ns: int, tick: dict | None) -> bytes:
        """One decision: take the tick's target and events, act if flying, queue the setpoint
        (``link.flush`` sends it); returns the state message to publish. ``ask``, ``act_together``
        and ``respond`` are the same in three steps, so that a process serving several agents
        runs their policy as one batch."""
        ask = self.ask(now_ns, tick)
        wanted = act_together([(self, ask)])[0] if ask.flying else None
        return self.respond(now_ns, tick, ask, wanted)

    def ask(self, now_ns: int, tick: dict | None) -> Ask:
        """Take the tick's target and events; what the policy is asked (``Ask.flying``: if at all)."""
        if tick is not None:
            self.target = np.asarray(tick["target"], dtype=float)
            if DROP_PAYLOAD in tick["events"] and tick["t_ns"] != self._events_done_ns:
                self.companion.release_payload()
            self._events_done_ns = int(tick["t_ns"])
        position = self.companion.position_ne()
        if position is None or not self.companion.flying:
            return Ask(position, None, None)
        neighbours = self._neighbours(position, tick)
        heard = None if self.peers is None else [[int(n["id"]), int(n["t_ns"])] for n in neighbours]
        return Ask(position, neighbours, heard)

    def respond(self, now_ns: int, tick: dict | None, ask: Ask, wanted: np.ndarray | None) -> bytes:
        """The policy's ``wanted`` velocity (None when it was not asked) within the limits, held
        while the swarm has not started; queue the setpoint; the state message to publish."""
        command = None
        if ask.position is not None and wanted is not None:
            command = self._limit(now_ns, ask.position, wanted)
            if self._holding(now_ns, tick):
                command = np.zeros(2)
        for msg in self.companion.step(now_ns, command):
            self.link.send(msg)
        self._watch(now_ns)
        state = self._state_message(now_ns, ask.position, -1 if tick is None else int(tick["t_ns"]))
        if ask.heard is not None:
            state["heard"] = ask.heard
        if self._flying_since_ns is not None and not self._released:
            state["holding"] = True
        return canonical_json(state)

    @property
    def batch_key(self) -> tuple[int, int, float]:
        """Agents with equal keys may be asked as one batch: one policy object, one observation."""
        return id(self.policy), self.slots, self.config.observation_range_m

    def _neighbours(self, position: np.ndarray, tick: dict | None) -> list[dict]:
        """The states this decision hears: its peers' on the wall clock, the tick's in lockstep."""
        if self.peers is not None:
            return self.peers.heard({"phase": Phase.FLYING.value, "position": list(position)}, *self._radio)
        return [] if tick is None else tick["neighbours"]

    def _holding(self, now_ns: int, tick: dict | None) -> bool:
        """Once flying: hover until the swarm has started (or ``start_wait_s`` passed); then
        never again. On the wall clock it has started when every agent of the swarm was heard
        flying; in lockstep when the harness says so (``swarm_started`` among a tick's events:
        every agent was flying at the tick before), since a tick brings only the neighbours."""
        if self._released:
            return False
        if self._flying_since_ns is None:
            self._flying_since_ns = now_ns
        waited_s = (now_ns - self._flying_since_ns) / 1e9
        if self.peers is not None:
            heard: dict[str, object] = {"heard_flying": self.peers.flying()}
            started = self.peers.flying() >= self.config.swarm_size - 1
        else:
            heard, started = {}, tick is not None and SWARM_STARTED in tick["events"]
        if started or waited_s > self.config.start_wait_s:
            self._released = True
            self._record(now_ns, "phase", "swarm_started", waited_s=waited_s, **heard)
        return not self._released

    def _at_start(self, position: np.ndarray) -> str:
        """Why not to arm a vehicle the harness did not place: it is not at its start."""
        assert self.config.start is not None
        off = portable.hypot(*(float(x) for x in position - np.asarray(self.config.start)))
        if off <= self.config.start_tolerance_m:
            return ""
        return (
            f"the vehicle is {off:.1f} m from its start {list(self.config.start)} (tolerance "
            f"{self.config.start_tolerance_m:g} m): not armed"
        )

    @property
    def _radio(self) -> tuple[float, int]:
        return self.config.observation_range_m, max(HEARD, self.config.neighbours)  # as the harness's radio

    def end(self) -> None:
        """Begin leaving the vehicle safe (``config.on_end``); ``decide`` carries it out."""
        self.companion.end(self.config.on_end)

    def take_events(self) -> list[dict]:
        out, self.events = self.events, []
        return out

    def _limit(self, now_ns: int, position: np.ndarray, command: np.ndarray) -> np.ndarray:
        """The policy's command within the limits; a limit that starts to bind is an event."""
        if not np.all(np.isfinite(command)):
            self._record(now_ns, "safety", "invalid_command", command=[repr(float(x)) for x in command])
            command = np.zeros(2)
        limited, bound = self.limits.apply(position, command)
        if self.companion.altitude_limited:
            bound.append(MAX_ALTITUDE)
        for name in sorted(set(bound) - self._binding):
            self._record(
                now_ns,
                "safety",
                name,
                position=[float(x) for x in position],
                asked=[float(x) for x in command],
                sent=[float(x) for x in limited],
            )
        self._binding = set(bound)
        return limited

    def _watch(self, now_ns: int) -> None:
        """What a run's events should show: what the autopilot said (STATUSTEXT, refusals), and
        the phases of a yield to a pilot, a failure, the end."""
        c = self.companion
        for name, detail in c.notes:
            self._record(now_ns, "autopilot", name, **detail)
        c.notes.clear()
        if c.phase is self._phase:
            return
        self._phase = c.phase
        if c.phase in (Phase.YIELDED, Phase.FAILED, Phase.ENDING, Phase.ENDED, Phase.LOST):
            detail = {"yielded_to": c.yielded_to} if c.phase is Phase.YIELDED else {}
            if c.phase is Phase.FAILED:
                detail["reason"] = c.failure
            self._record(now_ns, "phase", c.phase.value, **detail)

    def _record(self, now_ns: int, kind: str, name: str, **detail: object) -> None:
        self.events.append(event(now_ns, kind, name, agent=self.config.id, **detail))

    def service(self, now_ns: int) -> None:
        """Between decisions (no new position): the companion's heartbeat, start-up sequence and
        command protocol go on, without a setpoint. An autopilot reached by ``udpout://`` or a
        stream hears of us only from what we send, and ArduPilot streams no LOCAL_POSITION_NED
        until it is asked for it."""
        for msg in self.companion.step(now_ns, None, setpoints=False):
            self.link.send(msg)
        self._watch(now_ns)

    def _state_message(self, now_ns: int, position: np.ndarray | None, tick_ns: int) -> dict:
        s = self.companion.state
        here, remaining = (
            ([0.0, 0.0], 0.0)
            if position is None
            else ([float(x) for x in position], portable.hypot(*map(float, self.target - position)))
        )
        return {
            "t_ns": now_ns,
            "id": self.config.id,
            "position": here,
            "velocity": [float(s.velocity[0]), float(s.velocity[1])],
            "altitude_m": float(-s.position[2]),
            "remaining_m": remaining,
            "phase": self.companion.phase.value,
            "command": [float(x) for x in self.companion.command_ne],
            "tick_ns": tick_ns,
        }
