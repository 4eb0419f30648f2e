"""The agent process: the companion computer of vehicle i (or of a group of vehicles).

It runs each vehicle's ``Agent`` (``agents.companion.agent``) against the bus and the vehicle's
MAVLink link: the neighbours' states come from the harness's radio medium as ``agent/<i>/tick``,
and each agent publishes its own state (``agent/<i>/state``).

Lockstep: per tick, wait for the tick message, then for exactly one datagram from the vehicle
(its telemetry of this tick); decide; send exactly one datagram (the vehicle's next tick, even
if empty); publish the state (the harness's acknowledgement). Real time: decide on each
LOCAL_POSITION_NED with the newest tick message.
"""

from __future__ import annotations

import math
import select
import sys
import time
from collections.abc import Callable
from typing import TypeVar

import zenoh

from agents.companion.agent import Agent, act_together, warm_up
from agents.companion.autopilot_link import COMPONENT_ID, Phase
from agents.companion.config import AgentConfig
from agents.companion.neighbours import PeerRefused, PeerTable, tick_input
from agents.policies.policy import Policy, load_policy
from contracts import bus
from contracts.errors import HarnessError
from contracts.faults import ImpairedLink
from contracts.messages import canonical_json
from contracts.units import NS
from vehicles.mavlink import signing
from vehicles.mavlink.endpoints import Endpoint, open_endpoint
from vehicles.mavlink.link import MAX_PAYLOAD, PACK_BYTES, MavlinkLink
from vehicles.mavlink.streams import StreamLink

T = TypeVar("T")
POLL_S = 0.2
"""Longest single wait, so that a stop request is seen promptly."""
VEHICLE_SIDE = {"in": "out", "out": "in"}
"""A direction on the agent's end of a link, as the vehicle at the other end sees it."""
DELIVERY_S = 2.0
"""Lockstep: longest an agent of firmware waits for its commands to be in the firmware's socket,
and for what the firmware wrote to be in its own (on a loopback they are there when the write
returns, or microseconds later)."""
END_S = 4.0
"""Longest the agent of an autopilot spends leaving it safe once told to stop (within the
supervisor's first grace period)."""


class AgentNode(Agent):
    """Agent i on a bus session it is given, with its own MAVLink link: UDP to the emulated
    vehicle the harness started, or the autopilot at ``config.mavlink``."""

    def __init__(
        self,
        config: AgentConfig,
        session: zenoh.Session,
        policy: Policy | None = None,
        bundles: dict[str, bus.Bundler] | None = None,
    ) -> None:
        self.udp: MavlinkLink | None = None
        """The UDP link to an emulated vehicle (what lockstep runs on); None for a URL's end."""
        self.link: Endpoint
        if config.mavlink is not None:
            self.link = open_endpoint(config.mavlink, config.system_id, COMPONENT_ID)
        else:
            pack = MAX_PAYLOAD if config.lockstep else PACK_BYTES
            self.link = self.udp = MavlinkLink(
                config.system_id, COMPONENT_ID, config.telemetry_address, config.vehicle_address, pack_bytes=pack
            )
        if config.signing_key is not None:
            stamp = signing.wall_timestamp() if config.realtime else signing.timestamp(0)
            signing.enable(self.link.mav, signing.load_key(config.signing_key), stamp)
        super().__init__(config, self.link, policy)
        keys = bus.Keys(config.run)
        bundles = bundles or {}
        self._state = bus.Publisher(session, keys.agent(config.id, "state"), bundles.get("state"))
        self._events = bus.Publisher(session, keys.agent(config.id, "event"), bundles.get("event"))
        self._raw: dict[str, bus.Publisher] = {}
        self._chunks: dict[str, list[bytes]] = {"in": [], "out": []}
        """The link's raw MAVLink since the last decision, by direction as the vehicle sees it."""
        if config.record_link:
            self._raw = {d: bus.Publisher(session, keys.vehicle(config.id, f"mavlink/{d}")) for d in ("in", "out")}
            self.link.tap = self._tap_stream if isinstance(self.link, StreamLink) else self._tap_udp
        self._token = bus.declare_alive(session, keys, "agent", config.id)

    def _tap_stream(self, direction: str, data: bytes) -> None:
        """A stream's tap names the directions as the vehicle sees them (``StreamLink``)."""
        self._chunks[direction].append(data)

    def _tap_udp(self, direction: str, data: bytes) -> None:
        """A UDP link's tap names them as this end sees them: what the agent receives is what
        the vehicle sends (its "out"), and the other way round."""
        self._chunks[VEHICLE_SIDE[direction]].append(data)

    def publish(self, now_ns: int, state: bytes) -> None:
        """The state of a decision, then the events it raised, and the raw link if it is recorded."""
        self._state.put(now_ns, state)
        for direction, publisher in self._raw.items():
            if self._chunks[direction]:
                publisher.put(now_ns, b"".join(self._chunks[direction]))
                self._chunks[direction].clear()
        for e in self.take_events():
            self._events.put(e["t_ns"], canonical_json(e))

    @property
    def publishers(self) -> list[bus.Publisher]:
        return [self._state, self._events, *self._raw.values()]

    def close(self) -> None:
        self._token.undeclare()
        self.link.close()


class AgentHost:
    """Serves the agents of one process over one bus session; ``run`` until ``stop``.

    Lockstep, per tick: wait for every hosted agent's tick message and its vehicle's telemetry
    datagram; decide for each; publish each state (the harness's acknowledgement, on the
    critical path); send each vehicle its datagram (its next tick, needed only by the end of
    the next tick). Hosting several
    agents in one process (ROS 2's composition) and doing each kind of work back to back saves
    the wake-ups that dominate a tick's cost on small machines; the wall clock serves one agent
    per process.
    """

    def __init__(self, configs: list[AgentConfig]) -> None:
        first = configs[0]
        if any((c.bus, c.run, c.lockstep) != (first.bus, first.run, first.lockstep) for c in configs):
            raise ValueError("the agents of one process share one bus, run and clock")
        if not first.lockstep and len(configs) != 1:
            raise ValueError("on the wall clock a process serves one agent")
        self.config = first
        self.stopping = False
        self._session = bus.open_session(first.bus, listen=first.listen)
        keys = bus.Keys(first.run)
        ids = tuple(c.id for c in configs)
        grouped = len(configs) > 1
        tick_keys = [keys.agent(i, "tick") for i in ids] + (
            [bus.bundle_key(keys, "agent", ids, "tick")] if grouped else []
        )
        self._ticks = bus.Inbox(self._session, *tick_keys)
        self._bundles = (
            {s: bus.Bundler(self._session, bus.bundle_key(keys, "agent", ids, s)) for s in ("state", "event")}
            if grouped
            else {}
        )
        """A group's states and events of a tick, one bundle each (``contracts.bus``); the harness
        sends a group's ticks as one bundle too."""
        self._peer_states = None if first.lockstep else bus.Inbox(self._session, keys.agent("*", "state"))
        self.refused_ticks = 0
        self.undelivered: dict[int, int] = {}
        """Lockstep, agents of firmware: the ticks at which a firmware had not taken in their
        commands after DELIVERY_S (a re-run may then differ), by agent."""
        self.late_streams: dict[int, int] = {}
        """Lockstep, agents of firmware: the ticks at which what the firmware wrote had not all
        arrived after DELIVERY_S (taken a tick later: a re-run may then differ), by agent."""
        self.last_refused_tick = ""
        self._tick_seq: dict[int, int] = {}
        self._tick_ns: dict[int, int] = {}
        """Lockstep, per hosted agent: the next tick message's lowest sequence number, the last tick's time."""
        self._period_ns = int(round(NS / first.decision_hz))
        firmware = [c.id for c in configs if c.firmware_truth]
        self._truths = {i: bus.Inbox(self._session, keys.vehicle(i, "truth")) for i in firmware}
        """Lockstep, agents of firmware: their vehicle's truth of a tick (the physics holds the firmware
        there, so everything it sent of the tick is in the agent's link). Subscribed before the agents
        declare themselves alive: the physics sends its first truth once it sees them."""
        policies: dict[tuple[str, float], Policy] = {}
        """One policy object per spec and maximum speed (they hold no state): loaded once, and
        the agents that share one are asked as one batch."""
        for c in configs:
            if (c.policy, c.max_speed) not in policies:
                policies[c.policy, c.max_speed] = load_policy(c.policy, c.max_speed)
                warm_up(policies[c.policy, c.max_speed], c)
        self.agents = {
            c.id: AgentNode(c, self._session, policies[c.policy, c.max_speed], self._bundles) for c in configs
        }
        self._peers = {c.id: PeerTable(c.id) for c in configs if c.realtime}
        """Wall clock: the peers each agent heard."""
        for i, table in self._peers.items():
            self.agents[i].peers = table
        self._udp = {i: a.udp for i, a in self.agents.items() if a.udp is not None}
        """Lockstep: each agent's UDP link (its datagrams are the vehicle's clock)."""
        if first.lockstep and len(self._udp) + len(self._truths) != len(self.agents):
            raise ValueError("lockstep agents fly emulated vehicles over UDP, or firmware on the run's physics")
        radio = first.faults.link if first.faults is not None and first.realtime else ()
        seed = f"radio/{first.id}"
        self._radio_out = ImpairedLink[tuple[int, bytes]](radio, seed + "/out") if radio else None
        self._radio_in = ImpairedLink[tuple[int, bytes]](radio, seed + "/in") if radio else None
        """Wall clock: the radio's faults on the states this agent sends and hears (in lockstep the
        harness's medium plays them)."""
        self._truth_ns: dict[int, int] = {}
        """Lockstep, agents of firmware: the stamp of the newest truth of their vehicle."""
        self._tick: dict | None = None
        self._waiting: dict | None = None
        """Lockstep: the agents still waiting for their vehicle's datagram, by socket."""

    def stop(self) -> None:
        self.stopping = True

    def run(self) -> None:
        try:
            (self._run_lockstep if self.config.lockstep else self._run_realtime)()
        finally:
            self._report_refusals()
            ids = sorted(self.agents)
            publishers = [p for agent in self.agents.values() for p in agent.publishers]
            bus.report_sent(self._session, bus.Keys(self.config.run), f"agent-{ids[0]}-{ids[-1]}", publishers)
            for agent in self.agents.values():
                agent.close()
            self._session.close()

    def _report_refusals(self) -> None:
        """What the edge refused over the run, in the log: tick messages and peers' states."""
        peers = {i: (t.refused, t.last_refusal) for i, t in self._peers.items() if t.refused}
        if self.undelivered:
            print(
                f"agents {sorted(self.agents)}: commands not in the firmware's socket after {DELIVERY_S:g} s "
                f"(ticks, by agent): {self.undelivered}; a re-run may differ",
                file=sys.stderr,
            )
        if self.late_streams:
            print(
                f"agents {sorted(self.agents)}: the firmware's stream not all here after {DELIVERY_S:g} s "
                f"(ticks, by agent): {self.late_streams}; a re-run may differ",
                file=sys.stderr,
            )
        if self.refused_ticks or peers:
            print(
                f"agents {sorted(self.agents)}: refused {self.refused_ticks} tick messages "
                f"(the last: {self.last_refused_tick or '-'}); peer states refused (count, last reason): {peers}",
                file=sys.stderr,
            )

    # ------------------------------------------------------------------ loops
    def _run_lockstep(self) -> None:
        limit = self.config.start_timeout_s
        while not self.stopping:
            ticks = self._wait_ticks(limit)
            limit = self.config.tick_timeout_s
            if not ticks or not self._wait(self._receive_telemetry, "the vehicles' telemetry", limit):
                return
            self._finish_tick({i: ticks[i]["t_ns"] for i in sorted(ticks)}, self._decide(ticks))

    def _decide(self, ticks: dict[int, dict]) -> dict[int, bytes]:
        """Every hosted agent's decision of the tick, their policies asked as batches
        (``agent.act_together``): the state messages by agent index."""
        asks = {i: self.agents[i].ask(ticks[i]["t_ns"], ticks[i]) for i in sorted(ticks)}
        flying = [i for i, ask in asks.items() if ask.flying]
        wanted = dict(zip(flying, act_together([(self.agents[i], asks[i]) for i in flying])))
        return {i: self.agents[i].respond(ticks[i]["t_ns"], ticks[i], ask, wanted.get(i)) for i, ask in asks.items()}

    def _finish_tick(self, times: dict[int, int], states: dict[int, bytes]) -> None:
        """Send and publish what the agents decided, in the order the others wait on them: a
        firmware's commands first (its state lets its physics run the firmware on, which must find
        them in its link by then, or a re-run differs by when they arrived), then every state (what
        the harness waits for), then the emulated vehicles' datagrams (needed only by the end of
        the next tick: they are the vehicles' clock)."""
        for i in states:
            if i not in self._udp:
                self.agents[i].link.flush()
        for i in states:
            if i not in self._udp:
                self._delivered(i)
        for i, state in states.items():
            self.agents[i].publish(times[i], state)
        for bundle in self._bundles.values():
            bundle.flush()
        for i in states:
            if i in self._udp:
                self._udp[i].flush(always=True)

    def _delivered(self, i: int) -> None:
        """Wait until what agent i flushed to its firmware is in the firmware's socket (the far
        end's kernel acknowledged it: ``Endpoint.in_flight``), so that the firmware finds it at the
        first frame after its release, however busy the machine (else counted in ``undelivered``
        and said at the end: a firmware that does not read its link)."""
        _drain_wait(self.agents[i].link.in_flight, self.undelivered, i)

    def _receive_telemetry(self) -> bool:
        """Wait (at most POLL_S at a time) until every agent has its vehicle's datagram of the tick
        (for firmware: its truth of the tick, then all the firmware sent)."""
        if not self._firmware_telemetry():
            return False
        if self._waiting is None:
            self._waiting = {self._udp[i].socket: a for i, a in self.agents.items() if i in self._udp}
        if not self._waiting:  # only firmware here: nothing to select (an empty select sleeps)
            self._waiting = None
            return True
        readable, _, _ = select.select(list(self._waiting), [], [], POLL_S)
        for sock in readable:
            agent = self._waiting[sock]
            if self._udp[agent.config.id].receive_one(agent.companion.ingest, 0.0):
                del self._waiting[sock]
        if self._waiting:
            return False
        self._waiting = None
        return True

    def _firmware_telemetry(self) -> bool:
        """Whether every agent of firmware has its vehicle's truth of the tick, and then took in
        everything its link holds."""
        for i, inbox in self._truths.items():
            if self._truth_ns.get(i) == self._tick_ns.get(i):
                continue
            try:
                truth = inbox.get(POLL_S)
            except bus.BusTimeout:
                return False
            self._truth_ns[i] = truth.time_ns
            if truth.time_ns != self._tick_ns.get(i):
                return False
            agent = self.agents[i]
            self._arrived(i)
            while agent.link.receive_one(agent.companion.ingest, 0.0):
                pass
        return True

    def _arrived(self, i: int) -> None:
        """Wait until everything agent i's firmware wrote before its physics held it is in the
        agent's socket (the firmware's socket holds nothing unacknowledged: ``Endpoint.peer_in_flight``),
        so that the agent takes the firmware's stream up to the frame held at the tick, however the
        machine delivers it (else counted in ``late_streams``)."""
        _drain_wait(self.agents[i].link.peer_in_flight, self.late_streams, i)

    def _wait_ticks(self, limit_s: float) -> dict[int, dict]:
        """Every hosted agent's tick message of the next tick, by agent index."""
        ticks: dict[int, dict] = {}
        while len(ticks) < len(self.agents):
            received = self._wait(self._next_tick, "the harness's tick", limit_s)
            if received is None:
                return {}
            taken = self._checked_tick(received)
            if taken is not None:
                ticks[taken[0]] = taken[1]
        return ticks

    def _checked_tick(self, r: bus.Received) -> tuple[int, dict] | None:
        """A tick message of the harness (lockstep), or None: refused and counted. It must be
        stamped with its own time, carry a sequence number no lower than the next expected on its
        key, and be the tick after the agent's last one (a stranger's or a replayed tick is not)."""
        try:
            i = _index_of(r.key)
            tick = tick_input(r.payload)
            expected = self._tick_seq.get(i, 0)
            last = self._tick_ns.get(i)
            if r.seq < expected:
                raise PeerRefused(f"replayed: sequence number {r.seq}, expected {expected} or later")
            if r.time_ns != tick["t_ns"]:
                raise PeerRefused(f"stamped {r.time_ns} ns, says t_ns {tick['t_ns']}")
            if last is not None and tick["t_ns"] != last + self._period_ns:
                raise PeerRefused(f"t_ns {tick['t_ns']} is not the tick after {last}")
        except (PeerRefused, ValueError) as exc:
            self.refused_ticks += 1
            self.last_refused_tick = f"{r.key}: {exc}"
            return None
        self._tick_seq[i], self._tick_ns[i] = r.seq + 1, tick["t_ns"]
        return i, tick

    def _run_realtime(self) -> None:
        (agent,) = self.agents.values()
        try:
            while not self.stopping:
                self._realtime_step(agent)
        finally:
            if self.config.mavlink is not None:
                self._leave_safe(agent)

    def _realtime_step(self, agent: AgentNode) -> None:
        """Wait for telemetry (at most POLL_S); take the newest tick and the peers' states; decide
        on a new position."""
        before = agent.companion.state.time_ns
        agent.link.receive_one(agent.companion.ingest, POLL_S)
        self._take_inputs(agent)
        now = time.time_ns() - self.config.epoch_ns
        if agent.companion.state.time_ns not in (before, -1):
            state = agent.decide(now, self._tick)
            agent.link.flush()
            self._publish(agent, now, state)
            return
        if self.config.mavlink is not None:  # an emulated vehicle talks first; an autopilot may not
            agent.service(now)
            agent.link.flush()
        self._publish(agent, now, None)  # what the radio delayed

    def _publish(self, agent: AgentNode, now: int, state: bytes | None) -> None:
        """A decision's state (None: none now), through the radio's faults when it has any."""
        if self._radio_out is None:
            if state is not None:
                agent.publish(now, state)
            return
        if state is not None:
            self._radio_out.send(now, (now, state))
        for stamp, due in self._radio_out.arrived(now):
            agent.publish(stamp, due)

    def _take_inputs(self, agent: AgentNode) -> None:
        """The harness's newest tick (target, events) and the peers' states, each checked."""
        for received in self._ticks.drain():
            try:
                self._tick = tick_input(received.payload)
            except PeerRefused as exc:
                self.refused_ticks += 1
                print(f"agent {agent.config.id}: refused a tick message: {exc}", file=sys.stderr)
        assert self._peer_states is not None
        table, arrived = self._peers[agent.config.id], time.monotonic_ns()
        for index, payload in self._heard(self._peer_states.drain()):
            try:
                table.take(index, payload, arrived)
            except ValueError:
                table.refused += 1
        table.forget_stale(arrived)

    def _heard(self, received: list[bus.Received]) -> list[tuple[int, bytes]]:
        """The peers' states that reach this agent now: all of them, or what the radio's faults
        let through, when they arrive (a key that names no agent is -1, refused by the table)."""
        states = [(_index_or_none(r.key), r.payload) for r in received]
        if self._radio_in is None:
            return states
        now = time.time_ns() - self.config.epoch_ns
        for item in states:
            self._radio_in.send(now, item)
        return self._radio_in.arrived(now)

    def _leave_safe(self, agent: AgentNode) -> None:
        """On the way out (a stop, a failure): a hold, then land or RTL, for at most END_S."""
        agent.end()
        deadline = time.monotonic() + END_S
        try:
            while agent.companion.phase is Phase.ENDING and time.monotonic() < deadline:
                agent.link.receive_one(agent.companion.ingest, 0.05)
                now = time.time_ns() - self.config.epoch_ns
                state = agent.decide(now, self._tick)
                agent.link.flush()
                agent.publish(now, state)
        except (OSError, HarnessError) as exc:  # the link that failed the loop may be gone too
            print(f"agent {agent.config.id}: could not leave the vehicle safe: {exc}", file=sys.stderr)
        print(f"agent {agent.config.id}: left the vehicle {agent.companion.phase.value}", file=sys.stderr)

    def _next_tick(self) -> bus.Received | None:
        try:
            return self._ticks.get(POLL_S)
        except bus.BusTimeout:
            return None

    def _wait(self, attempt: Callable[[], T | None], what: str, limit_s: float) -> T | None:
        """Repeat ``attempt`` (a wait of at most POLL_S) until it yields, a stop, or ``limit_s``."""
        for _ in range(max(1, math.ceil(limit_s / POLL_S))):
            if self.stopping:
                stats = {i: a.link.stats for i, a in self.agents.items()}
                print(f"agents {sorted(self.agents)}: stopped while waiting for {what} ({stats})", file=sys.stderr)
                return None
            result = attempt()
            if result:
                return result
        raise HarnessError(f"agents {sorted(self.agents)}: no {what} for {limit_s:g} s")


def _drain_wait(queued: Callable[[], int], late: dict[int, int], i: int) -> None:
    """Poll ``queued()`` (bytes still on their way) until it is 0, at most DELIVERY_S; past that,
    count agent i in ``late`` and go on."""
    deadline = time.monotonic() + DELIVERY_S
    while queued() > 0:
        if time.monotonic() > deadline:
            late[i] = late.get(i, 0) + 1
            return
        time.sleep(0.0002)


def _index_or_none(key: str) -> int:
    try:
        return _index_of(key)
    except ValueError:
        return -1


def _index_of(key: str) -> int:
    """N of ``swarm/<run>/agent/N/<stream>``; ``ValueError`` if N is not a number."""
    return int(key.rsplit("/", 2)[-2])
