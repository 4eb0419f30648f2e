"""The timeline's faults as the harness plays them (docs/faults.md).

The harness does what a process cannot do to itself: SIGKILL or freeze (SIGSTOP, SIGCONT after a
wall-clock time) a vehicle, agent or recorder process, and, in lockstep, impair an agent's radio
in the medium it is. The faults inside a vehicle (its link, GPS, battery) are in its own
``FaultPlan`` (``plan_of``), played on its simulated time.

In lockstep a kill is deterministic: it strikes at the start of a tick, once the struck members'
truths of that tick are in (so every datagram before the tick has been taken), and the run goes
on without them. The survivor of a pair (the vehicle of a dead agent, the agent of a dead
vehicle) keeps its clock: a ``StandIn`` bound to the dead end's UDP address sends it one empty
datagram a tick, a silent link, so the vehicle's offboard-loss failsafe and the agent's link loss
fire on simulated time.
"""

from __future__ import annotations

import os
import signal
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from agents.scenario import TimelineEvent
from contracts.faults import ImpairedLink, LinkFault
from contracts.units import NS

if TYPE_CHECKING:
    from harness.run.launch import Plan
    from harness.run.supervise import ProcessEvent, Supervisor

Address = tuple[str, int]


class StandIn:
    """The dead end of a vehicle-agent link in lockstep: bound where the dead process was, it
    sends the survivor one empty datagram a tick (its clock) and drops what the survivor sends."""

    def __init__(self, bind: Address, peer: Address, first_tick: int) -> None:
        self.peer = peer
        self.first_tick = first_tick
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(bind)
        self._sock.setblocking(False)

    def tick(self, k: int) -> None:
        self._drain()
        if k >= self.first_tick:
            self._sock.sendto(b"", self.peer)

    def _drain(self) -> None:
        while True:
            try:
                self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return

    def close(self) -> None:
        self._sock.close()


@dataclass
class Frozen:
    """A process group stopped by the timeline, and the timer that continues it."""

    name: str
    pgid: int
    timer: threading.Timer

    def resume(self) -> None:
        self.timer.cancel()
        _signal(self.pgid, signal.SIGCONT)


def _signal(pgid: int, sig: signal.Signals) -> None:
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        pass


@dataclass
class Radio:
    """Lockstep: the agents' radio faults in the harness's medium. A state crosses its sender's
    and its receiver's faults (where both hold, the receiver's); a delayed one reaches the
    receiver at a later tick, and each receiver hears only the newest state of each sender."""

    faults: dict[int, tuple[LinkFault, ...]]
    seed: int
    _links: dict[tuple[int, int], ImpairedLink[tuple[int, int, bytes]]] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return any(self.faults.values())

    def carry(self, t_ns: int, heard: list[list[int]], states: dict[int, bytes]) -> list[list[bytes]]:
        """What each agent hears at ``t_ns``: the states of ``heard[i]`` (sender ids, from the
        medium) through the faults, and those that arrive late."""
        return [self._receive(t_ns, i, row, states) for i, row in enumerate(heard)]

    def _receive(self, t_ns: int, i: int, row: list[int], states: dict[int, bytes]) -> list[bytes]:
        faulty = {j: link for j in row if (link := self._link(i, j)) is not None}
        late = [(j, link) for (receiver, j), link in self._links.items() if receiver == i and len(link.line)]
        if not faulty and not late:
            return [states[j] for j in row]
        for j, link in faulty.items():
            link.send(t_ns, (t_ns, j, states[j]))
        newest = {j: (t_ns, states[j]) for j in row if j not in faulty}
        for (receiver, _), link in self._links.items():
            if receiver != i:
                continue
            for sent_ns, sender, payload in link.arrived(t_ns):
                if sender not in newest or newest[sender][0] <= sent_ns:
                    newest[sender] = (sent_ns, payload)
        return [newest[j][1] for j in sorted(newest)]

    def _link(self, receiver: int, sender: int) -> ImpairedLink[tuple[int, int, bytes]] | None:
        faults = self.faults.get(sender, ()) + self.faults.get(receiver, ())
        if not faults:
            return None
        key = (receiver, sender)
        if key not in self._links:
            self._links[key] = ImpairedLink(faults, f"{self.seed}/radio/{sender}->{receiver}")
        return self._links[key]


class FaultPlayer:
    """The harness's side of a run's faults: which are due, striking them, who is lost.

    Args:
        plan: the run (its scenario's faults, its process names and UDP ports).
        swarm, recorder: the supervisors of the swarm's processes and of the recorder.
    """

    def __init__(self, plan: Plan, swarm: Supervisor, recorder: Supervisor) -> None:
        self.plan = plan
        self._supervisors = {"vehicle": swarm, "agent": swarm, "recorder": recorder}
        self._pending = sorted(plan.scenario.faults, key=lambda e: e.at_s or 0.0)
        self.lost_agents: set[int] = set()
        self.lost_vehicles: set[int] = set()
        self.expected_exits: set[str] = set()
        """Processes the timeline killed: their exits are no failure of the run."""
        self.recorder_lost_ns: int | None = None
        self.struck: list[dict] = []
        """Every fault fired so far, as ``describe`` names it (the summary's ``faults``)."""
        self._frozen: dict[str, tuple[float, Frozen]] = {}
        self._stand_ins: dict[tuple[str, int], StandIn] = {}

    def due(self, t_ns: int) -> list[TimelineEvent]:
        """The faults due at ``t_ns``, taken out of the schedule."""
        out = []
        while self._pending and (self._pending[0].at_s or 0.0) * NS <= t_ns:
            out.append(self._pending.pop(0))
        return out

    def processes(self, e: TimelineEvent) -> list[tuple[str, tuple[int, ...]]]:
        """Each process a kill or freeze strikes (one per group the listed vehicles fall in)."""
        assert e.fault is not None
        role = e.fault.process
        if role == "recorder":
            return [("recorder", ())]
        return sorted({self.plan.process_of(role, i) for i in e.vehicles})

    def kill(self, role: str, name: str, ids: tuple[int, ...], k: int, t_ns: int) -> list[ProcessEvent]:
        """SIGKILL ``name`` and its group; the survivors of its pairs get stand-ins (lockstep).
        Returns the exits seen meanwhile."""
        self.expected_exits.add(name)
        exits = self._supervisors[role].kill(name)
        if role == "recorder":
            self.recorder_lost_ns = t_ns
        elif role == "agent":
            self.lost_agents.update(ids)
            self.lost_vehicles.update(i for i in ids if self.plan.scenario.vehicles[i].external)
        else:
            self.lost_vehicles.update(ids)
        if not self.plan.realtime and role != "recorder":
            self._stand_in_for(role, ids, k)
        return exits

    def _stand_in_for(self, role: str, ids: tuple[int, ...], k: int) -> None:
        """A stand-in for each dead ``role`` whose partner lives; none left where both are dead.
        A dead agent's vehicle waits for tick ``k``'s datagram; a dead vehicle's agent already
        has its telemetry of tick ``k``, and needs the next."""
        partner_lost = self.lost_vehicles if role == "agent" else self.lost_agents
        for i in ids:
            if i in partner_lost:
                old = self._stand_ins.pop(("vehicle" if role == "agent" else "agent", i), None)
                if old is not None:
                    old.close()
                continue
            link = self.plan.links[i]
            vehicle, agent = link.vehicle, link.agent
            if role == "agent":
                self._stand_ins[(role, i)] = StandIn(bind=agent, peer=vehicle, first_tick=k)
            else:
                self._stand_ins[(role, i)] = StandIn(bind=vehicle, peer=agent, first_tick=k + 1)

    def freeze(self, role: str, name: str, for_s: float) -> None:
        """SIGSTOP ``name``'s group; a timer SIGCONTs it after ``for_s`` wall seconds."""
        pgid = self._supervisors[role].pgid(name)
        if pgid is None:
            return
        timer = threading.Timer(for_s, _signal, (pgid, signal.SIGCONT))
        timer.daemon = True
        _signal(pgid, signal.SIGSTOP)
        timer.start()
        self._frozen[name] = (time.monotonic() + for_s, Frozen(name, pgid, timer))

    def frozen(self) -> list[str]:
        """The processes the timeline holds stopped now."""
        now = time.monotonic()
        self._frozen = {n: f for n, f in self._frozen.items() if f[0] > now}
        return sorted(self._frozen)

    def tick(self, k: int) -> None:
        """The stand-ins' datagrams of tick ``k``."""
        for stand_in in self._stand_ins.values():
            stand_in.tick(k)

    def close(self) -> None:
        """Continue every frozen process (a stopped one cannot stop by itself), close the stand-ins."""
        for _, f in self._frozen.values():
            f.resume()
        self._frozen.clear()
        for stand_in in self._stand_ins.values():
            stand_in.close()
        self._stand_ins.clear()


def process_state(pid: int) -> str:
    """What the kernel says of ``pid``: "stopped", "zombie", "" when running or unknown."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return ""
    return {"T": "stopped", "t": "stopped", "Z": "zombie", "D": "in the kernel"}.get(state, "")
