"""``swarm run``: start a scenario's processes, drive the clock, act as the radio medium, score.

The lockstep protocol (docs/architecture.md has the whole of it): at tick k (t = k * period)
the harness publishes ``clock`` and, for each agent, ``agent/<i>/tick`` (its target, one-shot
events, and the states of the agents within its observation range as they were published at
tick k-1). Each agent waits for that and for its vehicle's telemetry of t_k, decides, sends one
datagram to its vehicle and publishes ``agent/<i>/state``. Each vehicle, clocked by its agent's
datagrams, publishes ``vehicle/<i>/truth`` of t_k+1 (one tick ahead). Tick k+1 starts when the
harness holds all N states of tick k and all N truths of tick k.
"""

from __future__ import annotations

import json
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, TextIO

import numpy as np
import zenoh

from agents.scenario import Scenario, TimelineEvent
from contracts import bus
from contracts.errors import HarnessError, ProcessError
from contracts.messages import DROP_PAYLOAD, SWARM_STARTED, canonical_json, event
from contracts.units import NS
from harness.run.children import POLL_S, Children, Interrupted, Stopping
from harness.run.fault_plan import describe, radio_faults
from harness.run.faults import Radio, process_state
from harness.run.hosts import Hosts, router_config
from harness.run.intake import Intake
from harness.run.launch import Plan, member_names
from harness.run.medium import Tick, heard, tick_message
from harness.run.recorder_link import RECORDER_FINISH_S, RecorderLink
from harness.run.score import Score, reported_truth
from harness.run.supervise import ProcessEvent
from harness.run.timeline import Timeline
from harness.run.worker import Workers

CHECK_EVERY = 10
"""Ticks between looks at the children's exits (every wait longer than POLL_S looks too)."""
LATE_REPORT_S = 2.0
"""A tick waited on this long (wall clock) is reported on the progress stream, with who is late."""


class SwarmRun:
    """One run of a plan: ``start`` the processes, ``loop`` the clock, ``summary``."""

    def __init__(self, plan: Plan, session: zenoh.Session, progress: TextIO | None = sys.stderr) -> None:
        self.plan = plan
        self.s: Scenario = plan.scenario
        self.n = len(self.s.vehicles)
        self.keys = bus.Keys(plan.run_id)
        self.progress = progress
        self.period_ns = int(round(plan.period_s * NS))
        self.score = Score(self.s.goal_radius_m)
        self.timeline = Timeline(self.s.events, np.array([v.target for v in self.s.vehicles], dtype=float))
        workers = None if plan.hosts is None else Workers(session, plan.hosts, plan.run_id, self.on_process)
        self.children = Children(plan, bus.Presence(session, self.keys), workers, self.on_process)
        self.faults = self.children.faults
        self.recording = RecorderLink(plan, session, self.period_ns)
        self.radio = Radio({i: radio_faults(self.s, i) for i in range(self.n)}, plan.seed)
        """Lockstep: the agents' radio faults, in the medium (on the wall clock, in the agents)."""
        self.intake = Intake(self.keys, self.n)
        """The edge: what arrives on the bus is checked before it is used."""
        self.inbox = bus.Inbox(
            session, self.keys.agent("*", "state"), self.keys.vehicle("*", "truth"), self.keys.agent("*", "event")
        )
        self.external = [
            v.index for v in self.s.vehicles if v.external and not (v.firmware is not None and not plan.realtime)
        ]
        """Vehicles that are autopilots: their truth is what their agent reports (firmware in lockstep
        has its physics' truth)."""
        self.failures: dict[int, str] = {}
        """Why agents failed, from their events."""
        self.clock = bus.Publisher(session, self.keys.clock)
        self.events = bus.Publisher(session, self.keys.event)
        self.targets = bus.Publisher(session, self.keys.targets)
        # Lockstep: an agent group's ticks as bundles (contracts.bus), by the group's members.
        bundles = {
            ids: bus.Bundler(session, bus.bundle_key(self.keys, "agent", ids, "tick"))
            for ids in plan.groups()
            if len(ids) > 1 and not plan.realtime
        }
        bundle_of = {i: bundle for ids, bundle in bundles.items() for i in ids}
        self.group_ends = {ids[-1]: bundle for ids, bundle in bundles.items()}
        """A group's bundle by its last member, whose tick completes it."""
        self.ticks = [bus.Publisher(session, self.keys.agent(i, "tick"), bundle_of.get(i)) for i in range(self.n)]
        self.arrived: dict[int, Tick] = defaultdict(Tick)
        self.t_ns = 0
        self.end_reason = ""
        self.refused: list[tuple[int, int]] = []
        """Per vehicle: the datagrams and frames it refused so far (its newest truth)."""
        self.wall_s = 0.0
        self._pending_events: dict[int, list[str]] = defaultdict(list)
        self._swarm_started = False
        """Lockstep: whether the agents were told that the swarm starts (``SWARM_STARTED``)."""
        self._last_distance: np.ndarray | None = None
        self._last_progress = 0.0
        self._newest = Tick()
        """Real time: the newest state and truth of everyone."""
        self._last_truths: dict[int, dict] = {}
        """Each vehicle's newest truth (a lost vehicle is scored where it was last seen)."""
        self.pids: dict[str, int] = {}
        self._motion_pending: tuple | None = None

    # ------------------------------------------------------------------ start
    def publish_event(self, kind: str, name: str, **detail: Any) -> None:
        self.events.put(self.t_ns, canonical_json(event(self.t_ns, kind, name, **detail)))

    def on_process(self, e: ProcessEvent) -> None:
        self.pids[e.name] = e.pid
        if e.name == "recorder":
            return  # it cannot record its own start (published once it listens) or exit
        detail = {} if e.returncode is None else {"returncode": e.returncode}
        for member in member_names(e.name):
            self.publish_event(f"process_{e.kind}", member, **detail)

    def start(self, stopping: Stopping) -> None:
        """The recorder first (it records the others' starts), then the swarm."""
        self.children.start(stopping)
        self.publish_event("process_started", "recorder")
        self.children.start_swarm(stopping)

    def _check(self, stopping: Stopping) -> None:
        self.children.check(stopping)

    # ------------------------------------------------------------------ the clock
    def loop(self, stopping: Stopping) -> None:
        """Run ticks until success, the duration limit, a failure or ``stopping()``."""
        wall0 = time.monotonic()
        end_ns = int(self.s.duration_s * NS)
        first = 0
        if self.plan.realtime:  # t = 0 is the epoch, before the processes started: the first tick is now
            since_epoch_ns = time.time_ns() - self.plan.epoch_ns
            first = -(-since_epoch_ns // self.period_ns)
            wall0 -= since_epoch_ns / NS
        try:
            for k in range(first, end_ns // self.period_ns + 1):
                self.t_ns = k * self.period_ns
                self._await_recorder(stopping)
                self._begin_tick(k, stopping)
                self._score_motion()  # of the previous tick, while the agents work on this one
                tick = self._collect(stopping) if not self.plan.realtime else self._wait_wall(stopping)
                self._score(tick)
                if k % CHECK_EVERY == 0:
                    self._check(stopping)
                self._show(time.monotonic() - wall0)
                if self.score.arrived:
                    self.end_reason = "arrived"
                    break
            else:
                self.end_reason = "duration"
        finally:
            self.wall_s = time.monotonic() - wall0
            self._score_motion()
        if not self.plan.realtime:
            self._await_last_datagrams(stopping)
        self.publish_event("run_ended", self.end_reason, success=self.score.success)

    def _await_last_datagrams(self, stopping: Stopping) -> None:
        """The last tick is over when every vehicle has taken its agent's last datagram (and
        published it): its truth of the next tick says so. Without this the end of a recording
        would depend on how fast the vehicles were when the swarm was stopped."""
        after = self.arrived[self.t_ns + self.period_ns]
        alive = set(range(self.n)) - self.faults.lost_vehicles
        self._take_until(
            lambda: alive <= after.truths.keys(),
            stopping,
            lambda waited: (
                f"vehicles {sorted(alive - set(after.truths))} did not take the "
                f"last tick's datagram for {waited:.1f} s (logs in {self.plan.logs})"
            ),
        )

    def _await_recorder(self, stopping: Stopping) -> None:
        """Lockstep: hold the clock while the recording on disk lags too far behind it (unless
        the timeline killed the recorder)."""
        if self.plan.realtime or self.faults.recorder_lost_ns is not None:
            return
        check = partial(self._check, stopping)
        self.recording.hold(self.t_ns, check, lambda: bool(self.faults.frozen()), self.children.log("recorder"))

    def _begin_tick(self, k: int, stopping: Stopping) -> None:
        """Strike the faults due, fire the timeline, send every agent its tick message (first:
        they are what the tick waits on), then the clock, targets and events (for the recording)."""
        t = self.t_ns
        for fault in self.faults.due(t):
            self._strike(fault, k, stopping)
        self.faults.tick(k)
        started = self.score.mission_start_ns is not None
        if started and not self._swarm_started and not self.plan.realtime:
            self._swarm_started = True  # the start gate: every agent flew at the tick before
            for i in range(self.n):
                self._pending_events[i].append(SWARM_STARTED)
        fired = self.timeline.fire(t, self._last_distance, self.s.goal_radius_m, started)
        for e in fired:
            if e.action == DROP_PAYLOAD:
                for i in e.vehicles:
                    self._pending_events[i].append(DROP_PAYLOAD)
        for i, states in enumerate(self._radio(t)):
            if i not in self.faults.lost_agents:
                msg = tick_message(t, k, self.timeline.targets[i], self._pending_events.pop(i, []), states)
                self.ticks[i].put(t, msg)
            if i in self.group_ends:
                self.group_ends[i].flush()  # its agents start while the next group's ticks are made
        self.clock.put(t, canonical_json({"t_ns": t, "tick": k}))
        if k == 0 or any(e.action == "new_target" for e in fired):
            self.targets.put(t, canonical_json({"t_ns": t, "targets": self.timeline.targets.tolist()}))
        for e in fired:
            self.publish_event("timeline", e.action, vehicles=list(e.vehicles))

    def _radio(self, t: int) -> list[list[bytes]]:
        """Lockstep: the states each agent hears, as published at the previous tick. On the wall
        clock the agents hear each other directly, and the harness is not in that path."""
        if self.plan.realtime:
            return [[] for _ in range(self.n)]
        previous = self.arrived.pop(t - self.period_ns, Tick())
        return heard(t, previous, self.faults.lost_agents, self.s.agents, self.radio, self.n)

    # ------------------------------------------------------------------ faults
    def _strike(self, e: TimelineEvent, k: int, stopping: Stopping) -> None:
        """One fault of the timeline, recorded as an event. A kill in lockstep waits for the
        struck members' truths of this tick, so that it falls between the same datagrams in
        every run."""
        assert e.fault is not None
        detail = describe(e)
        if e.action in ("kill", "freeze"):
            for name, ids in self.faults.processes(e):
                if e.action == "kill":
                    self._kill(e.fault.process, name, ids, k, stopping)
                else:
                    self.faults.freeze(e.fault.process, name, e.fault.for_s or 0.0)
                self._say(f"fault: {e.action} {name}")
        self.faults.struck.append(dict(detail))
        detail.pop("at_s")
        self.publish_event("fault", e.action, **detail)

    def _kill(self, role: str, name: str, ids: tuple[int, ...], k: int, stopping: Stopping) -> None:
        if not self.plan.realtime and role != "recorder":
            tick = self.arrived[self.t_ns]
            wanted = set(ids) - self.faults.lost_vehicles
            self._take_until(lambda: wanted <= tick.truths.keys(), stopping, lambda w: self._late(tick, w))
        self.children.refuse_exits(self.faults.kill(role, name, ids, k, self.t_ns))

    def _say(self, text: str) -> None:
        if self.progress is not None:
            print(f"  t={self.t_ns / NS:7.1f} s  {text}", file=self.progress, flush=True)

    def _collect(self, stopping: Stopping) -> Tick:
        """Wait until every state and truth of this tick has arrived (lockstep)."""
        tick = self.arrived[self.t_ns]
        if stopping():
            raise Interrupted("interrupted")
        self._take_until(lambda: self._complete(tick), stopping, lambda w: self._late(tick, w))
        self._check_agents(tick)
        return tick

    def _complete(self, tick: Tick) -> bool:
        """Nothing of ``tick`` is missing; asked after every message, so the counts first (they
        fall short until the last one of a tick, and ``_missing`` builds sets)."""
        n, faults = self.n, self.faults
        if len(tick.states) < n - len(faults.lost_agents) or len(tick.truths) < n - len(faults.lost_vehicles):
            return False
        return not self._missing(tick)

    def _take_until(self, done: Callable[[], bool], stopping: Stopping, late: Callable[[float], str]) -> None:
        """Take states and truths until ``done()``; look at the children at every quiet POLL_S,
        say who is late every LATE_REPORT_S of wall time, give up (``late(seconds)`` says why)
        after the tick timeout (a scripted freeze does not count)."""
        waited = 0.0
        wall0 = reported = time.monotonic()
        while not done():
            try:
                self._take(self.inbox.get(POLL_S))
                for r in self.inbox.drain():
                    self._take(r)
            except bus.BusTimeout:
                if not self.faults.frozen():  # a scripted freeze is no one's lateness
                    waited += POLL_S
                self._check(stopping)
                if waited > self.plan.tick_timeout_s:
                    raise ProcessError(late(waited)) from None
                now = time.monotonic()
                if now - reported >= LATE_REPORT_S:  # on the wall clock: a busy machine polls late
                    reported = now
                    self._say(f"waiting: {late(now - wall0)}")

    def _take(self, r: bus.Received, slot: Tick | None = None) -> None:
        """One message from the bus, through the edge (``Intake``: a stranger's is refused)."""
        latest = None if self.plan.realtime else self.t_ns + 2 * self.period_ns
        m = self.intake.take(r, latest)
        if m is None:
            return
        i = m.index
        if m.stream == "event":
            self._agent_event(i, m.message)
            return
        slot = self.arrived[m.time_ns] if slot is None else slot
        if m.role == "agent":
            slot.states[i], slot.raw_states[i] = m.message, m.payload
            if i in self.external:
                slot.truths[i] = reported_truth(slot.states[i])
        else:
            slot.truths[i] = m.message

    def _agent_event(self, i: int, e: dict) -> None:
        if e["kind"] == "phase" and e["name"] == "failed":
            self.failures[i] = e["detail"].get("reason", "")
        if self.progress is not None and e["kind"] in ("phase", "safety"):
            print(f"  agent {i}: {e['kind']} {e['name']} {json.dumps(e['detail'])}", file=self.progress, flush=True)

    def _missing(self, tick: Tick) -> tuple[list[int], list[int]] | None:
        """The agents and vehicles (not lost to a fault) whose state and truth of ``tick`` are
        still missing; None when nothing is."""
        agents = sorted(set(range(self.n)) - self.faults.lost_agents - tick.states.keys())
        vehicles = sorted(set(range(self.n)) - self.faults.lost_vehicles - tick.truths.keys())
        return (agents, vehicles) if agents or vehicles else None

    def _late(self, tick: Tick, waited_s: float) -> str:
        agents, vehicles = self._missing(tick) or ([], [])
        notes = [self._late_process(role, i) for role, ids in (("agent", agents), ("vehicle", vehicles)) for i in ids]
        why = "; ".join(n for n in dict.fromkeys(notes) if n)
        return (
            f"tick at t={self.t_ns / NS:.1f} s: no state from agents {agents}, no truth from vehicles {vehicles} "
            f"for {waited_s:.1f} s{' (' + why + ')' if why else ''} (logs in {self.plan.logs})"
        )

    def _late_process(self, role: str, i: int) -> str:
        """What is known of the late member's process: frozen by the timeline, stopped, a zombie."""
        name, _ = self.plan.process_of(role, i)
        if name in self.faults.frozen():
            return f"{name} frozen by the timeline"
        pid = self.pids.get(name)
        state = process_state(pid) if pid is not None else ""
        return f"{name} is {state}" if state else ""

    def _check_agents(self, tick: Tick) -> None:
        failed = [i for i, s in tick.states.items() if s["phase"] == "failed"]
        if failed:
            why = self.failures.get(failed[0], "")
            log = self.children.log(f"agent/{failed[0]}")
            raise ProcessError(f"agents {failed} failed to take off{': ' + why if why else ''} (logs: {log})")

    # ------------------------------------------------------------------ real time
    def _wait_wall(self, stopping: Stopping) -> Tick:
        """Real time: sleep to the tick's wall time, then score the newest of everything."""
        due = self.plan.epoch_ns + self.t_ns
        while (left := due - time.time_ns()) > 0:
            self._check(stopping)
            time.sleep(min(left / NS, POLL_S))
        for r in self.inbox.drain():
            self._take(r, self._newest)
        self._check_agents(self._newest)
        return self._newest

    # ------------------------------------------------------------------ scoring
    def _score(self, tick: Tick) -> None:
        """One tick's score over the members a fault has not struck: a lost vehicle is no
        obstacle any more, the vehicle of a lost agent still is, and neither counts for success."""
        if self._missing(tick):
            return  # real time, before everyone has spoken
        self._last_truths.update(tick.truths)
        ids, lost_v, lost_a = range(self.n), self.faults.lost_vehicles, self.faults.lost_agents
        truths = [self._last_truths[i] for i in ids]
        pos = np.array([t["position"] for t in truths])
        vel = np.array([t["velocity"] for t in truths])
        airborne = np.array([not t["on_ground"] and i not in lost_v for i, t in enumerate(truths)])
        self.refused = [(t["refused_datagrams"], t["refused_frames"]) for t in truths]
        states = [tick.states.get(i) if i not in lost_a else None for i in ids]
        flying = np.array([s is not None and s["phase"] == "flying" for s in states])
        command = np.array([s["command"] if s is not None else [0.0, 0.0] for s in states])
        counted = np.array([i not in lost_v and i not in lost_a for i in ids])
        self._last_distance = self.score.goal(
            self.t_ns, pos, flying, self.timeline.targets, self.timeline.done, counted
        )
        self._motion_pending = (pos, vel, airborne, flying, command)
        if not self.plan.realtime:
            self.arrived[self.t_ns] = Tick(states=tick.states, raw_states=tick.raw_states)  # the medium's input

    def _score_motion(self) -> None:
        """The heavier half of scoring, off the critical path (see ``loop``)."""
        if self._motion_pending is not None:
            self.score.motion(*self._motion_pending)
            self._motion_pending = None

    def _show(self, wall_s: float) -> None:
        if self.progress is None or wall_s - self._last_progress < 1.0 or self._last_distance is None:
            return
        self._last_progress = wall_s
        d = self._last_distance
        rtf = self.t_ns / NS / max(wall_s, 1e-9)
        print(
            f"  t={self.t_ns / NS:7.1f} s  {rtf:5.1f}x real time  to goal: max {d.max():6.1f} m, "
            f"mean {d.mean():6.1f} m",
            file=self.progress,
            flush=True,
        )

    def shutdown(self, summary: dict | None) -> None:
        """Stop the swarm (its exits are recorded), hand the recorder the run's facts and the
        end, let it finish by itself; escalate only if it does not."""
        self.faults.close()
        survivors = self.children.stop_swarm()
        if survivors:
            self.publish_event("processes_survived", "supervisor", pids=survivors)
            print(f"swarm: processes {survivors} survived SIGKILL", file=sys.stderr)
        if summary is not None:
            self.recording.publish_facts(self.t_ns, summary, self.wall_s, self.pids)
        harness = [self.clock, self.events, self.targets, *self.ticks]
        self.recording.stop(self.t_ns, {p.key: p.sent for p in harness})
        self.children.recorder.wait(RECORDER_FINISH_S)
        self.children.recorder.shutdown()
        if self.faults.recorder_lost_ns is not None and (said := self.recording.recover()):
            self._say(said)

    def summary(self) -> dict:
        """The score and the run's facts. Its times all count from the run's t = 0 (lockstep: the
        first tick; on the wall clock: the epoch, before the processes started) to its end:
        ``simulated_s`` on the run's clock, ``wall_s`` on the wall clock, and ``real_time_factor``
        is the one over the other. ``grouping``: the vehicles per process, and why (not part of
        what a re-run compares: the recording is the same whatever the grouping)."""
        out = self.score.summary()
        out["faults"] = self.faults.struck
        out["lost"] = {"agents": sorted(self.faults.lost_agents), "vehicles": sorted(self.faults.lost_vehicles)}
        if self.faults.recorder_lost_ns is not None:
            out["recorder_killed_s"] = self.faults.recorder_lost_ns / NS
        out["refused_bus_messages"] = dict(self.intake.refused)
        out["refused_datagrams"] = sum(d for d, _ in self.refused)
        out["refused_frames"] = sum(f for _, f in self.refused)
        for v, (d, f) in zip(out["vehicles"], self.refused):
            v["refused_datagrams"], v["refused_frames"] = d, f
        out.update(
            {
                "scenario": self.s.name,
                "seed": self.plan.seed,
                "clock": "realtime" if self.plan.realtime else "lockstep",
                "end": self.end_reason,
                "simulated_s": self.t_ns / NS,
                "wall_s": self.wall_s,
                "real_time_factor": self.t_ns / NS / self.wall_s if self.wall_s > 0 else None,
                "grouping": self.plan.grouping.to_summary(),
            }
        )
        return out


def _router(hosts: Hosts) -> zenoh.Session:
    try:
        return zenoh.open(router_config(hosts, hosts.harness))
    except zenoh.ZError as exc:
        raise ProcessError(f"cannot open the harness's router ({hosts.harness.endpoint}): {exc}") from None


# ----------------------------------------------------------------------------- the whole run
EXIT_COMPLETED, EXIT_FAILED, EXIT_INTERRUPTED = 0, 3, 130


@dataclass
class Outcome:
    exit_code: int
    summary: dict | None
    error: str = ""


def execute(plan: Plan, stopping: Stopping, progress: TextIO | None = sys.stderr) -> Outcome:
    """Start, run and stop everything of ``plan``; the recording is finalized in every case."""
    router = bus.open_session(plan.endpoint, router=True) if plan.hosts is None else _router(plan.hosts)
    with router as session:
        swarm = SwarmRun(plan, session, progress)
        outcome = Outcome(EXIT_FAILED, None, "not started")
        try:
            swarm.start(stopping)
            swarm.loop(stopping)
            outcome = Outcome(EXIT_COMPLETED, swarm.summary())
        except Interrupted:
            swarm.end_reason = "interrupted"
            swarm.publish_event("run_ended", "interrupted", success=False)
            outcome = Outcome(EXIT_INTERRUPTED, swarm.summary(), "interrupted")
        except HarnessError as exc:
            swarm.end_reason = "failed"
            swarm.publish_event("run_ended", "failed", success=False, error=str(exc))
            outcome = Outcome(EXIT_FAILED, swarm.summary(), str(exc))
        finally:
            swarm.shutdown(outcome.summary)
            if outcome.summary is not None and swarm.recording.recovered is not None:
                outcome.summary["recovered"] = swarm.recording.recovered
    return outcome
