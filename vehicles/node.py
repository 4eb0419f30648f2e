"""A vehicle on the run's bus: ground truth and the raw link published on Zenoh, and in lockstep
a vehicle clocked by its link.

Lockstep (see docs/architecture.md, "The lockstep protocol"): the vehicle sends its telemetry of
t = 0 at start, then for every datagram its agent sends (exactly one per tick, possibly empty)
it handles the datagram's messages at the current time t_k, advances the physics one tick to
t_k+1 and sends the telemetry of t_k+1 as one datagram. A setpoint computed from the telemetry
of t_k therefore acts from t_k on, as an action does in the training environment. The vehicle
never reads the wall clock; the harness paces the agents, and the agents pace their vehicles.

Real time: the vehicle's ordinary wall-clock loop, publishing truth at each autopilot update.
"""

from __future__ import annotations

import dataclasses
import math
import select
import sys
import time
from dataclasses import dataclass

import zenoh

from contracts import bus
from contracts.messages import canonical_json
from contracts.units import NS
from vehicles.dynamics.model_params import VehicleParams
from vehicles.dynamics.shared import ModelSlot, SharedModel
from vehicles.mavlink.link import MavlinkLink
from vehicles.vehicle import Vehicle, VehicleConfig

POLL_S = 0.2
"""Longest wait for a datagram before checking for a stop request (signals land in between)."""


@dataclass(frozen=True)
class BusOptions:
    """How the vehicles of one process join a run's bus."""

    endpoint: str
    """The run's Zenoh router, ``tcp/127.0.0.1:PORT``."""
    run: str
    """The run's key prefix: ``swarm/<run>/...``."""
    lockstep_period_s: float | None = None
    """The tick of a lockstep run; None on the wall clock."""
    epoch_ns: int = 0
    """On the wall clock: the run's t = 0 (``time.time_ns()``); bus messages are stamped against it."""

    def __post_init__(self) -> None:
        if self.lockstep_period_s is not None and not 0.001 <= self.lockstep_period_s <= 2.0:
            raise ValueError(f"lockstep period must be in [0.001, 2] s, got {self.lockstep_period_s}")


@dataclass(frozen=True)
class Member:
    """One vehicle of a process: its configuration and where its home is in the scenario frame."""

    config: VehicleConfig
    offset_ne: tuple[float, float] = (0.0, 0.0)
    """m north, east of the scenario frame's centre (positions in truth messages)."""


STREAMS = ("truth", "mavlink/in", "mavlink/out")
"""What a vehicle publishes, each on ``vehicle/<i>/<stream>``."""


class VehicleNode:
    """One vehicle on a bus session it is given: publishes its truth and raw link."""

    def __init__(
        self,
        member: Member,
        session: zenoh.Session,
        options: BusOptions,
        model: ModelSlot | None = None,
        bundles: dict[str, bus.Bundler] | None = None,
    ) -> None:
        self.options = options
        self.offset_ne = member.offset_ne
        keys = bus.Keys(options.run)
        self._in: list[bytes] = []
        self._out: list[bytes] = []
        self.vehicle = Vehicle(member.config, tap=self._tap, model=model)
        index, bundles = member.config.id, bundles or {}
        self._truth, self._raw_in, self._raw_out = (
            bus.Publisher(session, keys.vehicle(index, stream), bundles.get(stream)) for stream in STREAMS
        )
        self._token = bus.declare_alive(session, keys, "vehicle", index)
        self.now_ns = 0
        self._next_truth_ns = 0
        self._truth_period_ns = int(round(NS / member.config.update_hz))

    def _tap(self, direction: str, data: bytes) -> None:
        (self._in if direction == "in" else self._out).append(data)

    @property
    def link(self) -> MavlinkLink:
        return self.vehicle.link

    @property
    def publishers(self) -> list[bus.Publisher]:
        return [self._truth, self._raw_in, self._raw_out]

    def close(self) -> None:
        print(
            f"vehicle {self.vehicle.config.id}: stopped at t={self.now_ns / NS:.1f} s ({self.link.stats})",
            file=sys.stderr,
        )
        self._token.undeclare()
        self.link.close()

    # ------------------------------------------------------------------ lockstep
    def receive(self) -> bool:
        """Take the agent's datagram of this tick if it is there (the socket was readable)."""
        v = self.vehicle
        if not v.link.receive_one(v.handle, 0.0):
            return False
        self._publish_in(self.now_ns)
        return True

    def send(self) -> None:
        """This tick's telemetry as one datagram."""
        self.link.flush(always=True)

    def publish(self) -> None:
        """This tick's truth and raw link on the bus."""
        self._publish(self.now_ns)

    # ------------------------------------------------------------------ wall clock
    def run_wall_clock(self, duration_s: float | None) -> None:
        self.vehicle.run(duration_s, after_step=self._after_wall_step)

    def _after_wall_step(self, now_ns: int) -> None:
        self.now_ns = now_ns
        stamp = time.time_ns() - self.options.epoch_ns
        self._publish_in(stamp)
        if now_ns >= self._next_truth_ns:
            self._next_truth_ns = max(self._next_truth_ns + self._truth_period_ns, now_ns)
            self._publish(stamp)
        else:
            self._publish_out(stamp)

    # ------------------------------------------------------------------ publishing
    def _publish_in(self, stamp_ns: int) -> None:
        """The datagrams received, stamped with the time they were acted on (not the empty ones
        that only mark a lockstep tick: they hold no frame)."""
        for data in self._in:
            if data:
                self._raw_in.put(stamp_ns, data)
        self._in.clear()

    def _publish_out(self, stamp_ns: int) -> None:
        """The frames sent since the last call, as they went out."""
        if self._out:
            self._raw_out.put(stamp_ns, b"".join(self._out))
            self._out.clear()

    def _publish(self, stamp_ns: int) -> None:
        self._publish_out(stamp_ns)
        self._truth.put(stamp_ns, canonical_json(truth(self.vehicle, stamp_ns, self.offset_ne)))


class VehicleHost:
    """Serves the vehicles of one process over one bus session; ``run`` until ``stop``.

    In lockstep the process works in rounds: it waits (a ``select`` over their sockets) until
    every vehicle has its agent's datagram of the tick, steps them all as one batch of the model
    (``vehicles.dynamics.shared``), then sends all the telemetry and then publishes. Hosting several
    vehicles in one process (ROS 2's composition), one physics call for all and each kind of
    work back to back save the wake-ups and overheads that dominate a tick's cost on small
    machines (docs/benchmarks.md). The wall clock serves one vehicle per process.
    """

    def __init__(self, members: list[Member], options: BusOptions) -> None:
        if options.lockstep_period_s is None and len(members) != 1:
            raise ValueError("on the wall clock a process serves one vehicle")
        self.options = options
        self.stopping = False
        self.shared = None if options.lockstep_period_s is None else _shared_model(members)
        self._session = bus.open_session(options.endpoint)
        slots = [None] * len(members) if self.shared is None else [self.shared.slot(j) for j in range(len(members))]
        ids = tuple(m.config.id for m in members)
        keys = bus.Keys(options.run)
        self._bundles = (
            {s: bus.Bundler(self._session, bus.bundle_key(keys, "vehicle", ids, s)) for s in STREAMS}
            if len(members) > 1
            else {}
        )
        """A group's per-tick messages, one bundle per stream (``contracts.bus``)."""
        self.nodes = [VehicleNode(m, self._session, options, slot, self._bundles) for m, slot in zip(members, slots)]

    def stop(self) -> None:
        self.stopping = True
        for node in self.nodes:
            node.vehicle.stop()

    def run(self, duration_s: float | None = None) -> None:
        try:
            if self.shared is None or self.options.lockstep_period_s is None:
                self.nodes[0].run_wall_clock(duration_s)
            else:
                self._run_lockstep(self.shared, self.options.lockstep_period_s, duration_s)
        finally:
            ids = [node.vehicle.config.id for node in self.nodes]
            publishers = [p for node in self.nodes for p in node.publishers]
            bus.report_sent(self._session, bus.Keys(self.options.run), f"vehicle-{ids[0]}-{ids[-1]}", publishers)
            for node in self.nodes:
                node.close()
            self._session.close()

    def _run_lockstep(self, shared: SharedModel, period_s: float, duration_s: float | None) -> None:
        end_ns = math.inf if duration_s is None else duration_s * NS
        rounds = LockstepRounds(shared, [node.vehicle for node in self.nodes], int(round(period_s * NS)))
        rounds.start()
        self._send_and_publish(rounds.now_ns)
        while rounds.now_ns < end_ns and self._receive_all():
            self._send_and_publish(rounds.advance())

    def _send_and_publish(self, now_ns: int) -> None:
        """All datagrams back to back (the agents wake once), then the bus."""
        for node in self.nodes:
            node.now_ns = now_ns
            node.send()
        for node in self.nodes:
            node.publish()
        for bundle in self._bundles.values():
            bundle.flush()

    def _receive_all(self) -> bool:
        """Wait until every vehicle has its datagram of this tick; False on a stop."""
        waiting = {node.link.socket: node for node in self.nodes}
        while waiting:
            if self.stopping:
                return False
            readable, _, _ = select.select(list(waiting), [], [], POLL_S)
            for sock in readable:
                if waiting[sock].receive():
                    del waiting[sock]
        return True


def _shared_model(members: list[Member]) -> SharedModel:
    """One batch of the model for every vehicle of the process (alike but for their seeds)."""
    disturbances = {dataclasses.replace(m.config.disturbances, seed=0) for m in members}
    if len(disturbances) != 1:
        raise ValueError("lockstep vehicles of one process share one batch of the model: one wind, one noise level")
    seeds = tuple(m.config.disturbances.seed for m in members)
    return SharedModel(VehicleParams(disturbances=members[0].config.disturbances), len(members), seeds)


class LockstepRounds:
    """The vehicles of one process in lockstep, without the bus: ticks of ``period_ns``, one
    physics call for all of them (their models are the slots of ``shared``). The caller hands
    each vehicle its agent's datagram of a tick, then ``advance``; the telemetry it queues is
    sent by ``link.flush(always=True)``."""

    def __init__(self, shared: SharedModel, vehicles: list[Vehicle], period_ns: int) -> None:
        self.shared = shared
        self.vehicles = vehicles
        self.period_ns = period_ns
        self.steps = period_ns // vehicles[0].dt_ns
        self.now_ns = 0

    def start(self) -> None:
        """Queue the telemetry of t = 0."""
        for v in self.vehicles:
            v.stepped_to(0)

    def advance(self) -> int:
        """Every vehicle has handled its datagram of tick ``now_ns``: act on it from now on,
        step one tick, queue that tick's telemetry. Returns the new time."""
        for v in self.vehicles:
            v.replan(self.now_ns)
        self.shared.step([v.reference for v in self.vehicles], self.steps)
        self.now_ns += self.period_ns
        for v in self.vehicles:
            v.stepped_to(self.now_ns)
        return self.now_ns


def truth(vehicle: Vehicle, now_ns: int, offset_ne: tuple[float, float]) -> dict:
    """The ``vehicle/<i>/truth`` message: state in the scenario frame."""
    m, ap = vehicle.model, vehicle.autopilot
    p, v = m.position_ned, m.velocity_ned
    return {
        "t_ns": now_ns,
        "position": [float(p[0]) + offset_ne[0], float(p[1]) + offset_ne[1], float(p[2])],
        "velocity": [float(x) for x in v],
        "attitude": [float(x) for x in m.attitude],
        "armed": ap.armed,
        "mode": ap.mode.name,
        "on_ground": ap.on_ground,
        "payload_kg": m.payload_kg,
        "refused_datagrams": vehicle.link.stats.refused_datagrams,
        "refused_frames": vehicle.link.stats.refused_frames,
    }
