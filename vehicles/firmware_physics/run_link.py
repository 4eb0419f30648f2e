"""A firmware's physics on a run's bus, for either firmware: what it recorded, and the firmware held
at each tick of a lockstep run's clock.

Both ``ardupilot_json.JsonSession`` and ``px4_hil.HilSession`` are ``Frames``: the physics they
step, the last frame's number and answer, and their counts. ``BusRecord`` publishes them as
``vehicle/<index>/physics``; ``TickGate`` holds the firmware whenever the physics reaches the next
tick, until the vehicle's agent has decided on it.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, Self, TypeVar

from contracts import bus
from contracts.argv import FLOAT, INT, PAIR, STR, Address, ArgvConfig, option, parse_args
from contracts.errors import ConfigError, HarnessError
from contracts.messages import canonical_json
from contracts.units import NS
from vehicles.firmware_physics.servo_physics import Sensors, ServoPhysics


class Frames(Protocol):
    """One firmware's frames as its physics answered them."""

    physics: ServoPhysics
    counts: Counter[str]
    """What happened to its frames, by name; ``refused <reason>`` for each refused message."""
    last_count: int | None
    """The number of the last frame stepped."""
    answered: Sensors | None
    """The state the last answer reported (noise included)."""


WALL_CLOCK_COUNTS = ("resent",)
"""The counts (by prefix) that depend on the wall clock (ArduPilot repeats a frame after a second
without an answer): in lockstep they stay out of the recording, in the process's log at its end."""


class BusRecord:
    """The physics on a run's bus, for its recording: ``vehicle/<index>/physics`` (what it answered
    and the servo outputs it was given) every ``period_s`` of physics time, stamped on the run's
    clock. In lockstep that is the physics' own time since ``origin_s`` (``TickGate`` holds the
    firmware at each tick, so the firmware's time is the run's, however slow the machine); on the
    wall clock it is ns since ``epoch_ns``, as a vehicle of a wall-clock run stamps its truth."""

    def __init__(
        self, endpoint: str, run: str, index: int, epoch_ns: int, period_s: float = 0.1, lockstep: bool = False
    ) -> None:
        self.session = bus.open_session(endpoint)
        self.keys = bus.Keys(run)
        self.publisher = bus.Publisher(self.session, self.keys.vehicle(index, "physics"))
        self.publishers = [self.publisher]
        """Every publisher on this session (a gate adds its own): their counts are reported at close."""
        self.index, self.epoch_ns, self.period_s, self.lockstep = index, epoch_ns, period_s, lockstep
        self._next = 0
        """The next message is due at ``_next * period_s`` of physics time."""
        self.origin_s: float | None = 0.0
        """The physics time of the run's t = 0 in lockstep (``TickGate``); None: the run's clock has
        not started (a firmware booting before its agent is there), and nothing is published."""

    def after_frame(self, session: Frames) -> None:
        physics = session.physics
        if self.lockstep and self.origin_s is None:
            return
        t, period = physics.time_s, self.period_s
        slack = 1e-9  # k * period may round above the frame's own time (3 * 0.1 > 360 / 1200)
        if t + slack < (self._next - 1) * period:  # the firmware restarted: physics time went back
            self._next = 0
        if t + slack < self._next * period:
            return
        self._next = int((t + slack) / period) + 1
        sensors, mix = session.answered, physics.mix
        assert sensors is not None  # told after an answer
        message = {
            "time_s": t,
            "frame": session.last_count,
            "pwm": list(physics.pwm),
            "mix": [mix.throttle, mix.roll, mix.pitch, mix.yaw],
            "position": list(sensors.position),
            "velocity": list(sensors.velocity),
            "attitude": list(sensors.attitude),
            "gyro": list(sensors.gyro),
            "accel_body": list(sensors.accel_body),
            "counts": self._counts(session),
        }
        stamp = round((t - (self.origin_s or 0.0)) * NS) if self.lockstep else time.time_ns() - self.epoch_ns
        self.publisher.put(stamp, canonical_json(message))

    def _counts(self, session: Frames) -> dict[str, int]:
        counts = dict(session.counts)
        if self.lockstep:  # a re-run must find the same
            counts = {k: v for k, v in counts.items() if not k.startswith(WALL_CLOCK_COUNTS)}
        return counts

    def close(self) -> None:
        bus.report_sent(self.session, self.keys, f"physics-{self.index}", self.publishers)
        self.session.close()


class TickGate:
    """The firmware on a run's lockstep clock: one tick of physics time at a time.

    When the physics reaches tick k's time t_k, the next frame is held: the gate publishes the
    vehicle's truth of t_k (``vehicle/<index>/truth``, in the scenario frame, as an emulated vehicle
    does) and waits for its agent's state of tick k (``agent/<index>/state`` stamped t_k: the
    agent has decided on the telemetry the firmware sent up to t_k, and its setpoint is on its
    way to the firmware). Then the firmware runs on to t_k+1. Nothing reads the wall clock: the
    firmware runs as fast as the swarm's slowest member allows.

    A firmware that needs time to pass before it can talk to its agent (PX4 runs its start-up
    script on the simulator's clock) is gated with ``boots_first``: until the agent is there the
    physics runs on (``started`` is False), and the run's t = 0 is the physics time at which it
    came (``origin_s``); ArduPilot waits for its link before its first frame, and its gate holds
    from physics time 0."""

    def __init__(
        self,
        record: BusRecord,
        period_s: float,
        offset_ne: tuple[float, float],
        limit_s: float = 600.0,
        boots_first: bool = False,
    ):
        self.record, self.period_s, self.offset_ne, self.limit_s = record, period_s, offset_ne, limit_s
        self.truth = bus.Publisher(record.session, record.keys.vehicle(record.index, "truth"))
        record.publishers.append(self.truth)
        self.states = bus.Inbox(record.session, record.keys.agent(record.index, "state"))
        self._presence = bus.Presence(record.session, record.keys)
        """Until the agent is there, a truth would reach no one: the first waits for it."""
        self.tick = 0
        """The tick whose time the physics reaches next."""
        self.stopping = False
        self.origin_s = 0.0
        """Physics time at the run's t = 0."""
        self.started = not boots_first
        if boots_first:
            record.origin_s = None

    def due(self, physics: ServoPhysics) -> bool:
        """Whether the physics stands at the next tick's time (the next frame waits); while a
        ``boots_first`` firmware's agent is not there yet, never (and its coming starts the clock)."""
        if not self.started:
            self._presence.update(0.0)
            if f"agent/{self.record.index}" not in self._presence.alive:
                return False
            self.started, self.origin_s = True, physics.time_s
            self.record.origin_s = physics.time_s
            return True
        return physics.time_s + 1e-9 >= self.origin_s + self.tick * self.period_s

    def hold(self, session: Frames) -> bool:
        """Publish the truth of this tick and wait for the agent's decision on it; False when
        stopped or after ``limit_s`` without it."""
        t_ns = round(self.tick * self.period_s * NS)
        deadline = time.monotonic() + self.limit_s
        agent = f"agent/{self.record.index}"
        while agent not in self._presence.alive and not self.stopping and time.monotonic() < deadline:
            self._presence.update(0.1)
        self.truth.put(t_ns, canonical_json(self._truth(session, t_ns)))
        while not self.stopping and time.monotonic() < deadline:
            try:
                state = self.states.get(0.1)
            except bus.BusTimeout:
                continue
            if state.time_ns == t_ns:
                self.tick += 1
                return True
        return False

    def _truth(self, session: Frames, t_ns: int) -> dict:
        physics = session.physics
        s = physics.truth()
        n, e, d = s.position
        return {
            "t_ns": t_ns,
            "position": [n + self.offset_ne[0], e + self.offset_ne[1], d],
            "velocity": list(s.velocity),
            "attitude": list(s.attitude),
            "armed": physics.armed,
            "mode": "FIRMWARE",
            "on_ground": bool(physics.model.on_ground[0, 0]),
            "payload_kg": float(physics.model.payload_kg[0, 0]),
            "refused_datagrams": sum(v for k, v in session.counts.items() if k.startswith("refused")),
            "refused_frames": 0,
        }


@dataclass(frozen=True)
class RunLinkOptions(ArgvConfig):
    """A firmware physics' place in a run: its bus, its vehicle, its clock."""

    PROG = "run link"

    bus: str | None = option(
        "--bus", "a run's Zenoh router: publish vehicle/ID/physics there (state and motor outputs)", STR, default=None
    )
    run: str = option("--run", "the run's key prefix swarm/RUN/", STR, default="run")
    id: int = option("--id", "the vehicle's index in the run", INT, default=0)
    lockstep_s: float | None = option(
        "--lockstep",
        "on the run's clock (needs --bus): hold the firmware at each tick of this many seconds",
        FLOAT,
        default=None,
    )
    offset_ne: tuple[float, float] = option(
        "--offset", "N,E of home in the scenario frame, m (positions in truth messages)", PAIR, default=(0.0, 0.0)
    )
    epoch_ns: int = option(
        "--epoch-ns", "the run's t = 0 as Unix ns (what its messages are stamped against)", INT, default=0
    )

    def __post_init__(self) -> None:
        if self.lockstep_s is not None and (self.bus is None or not 0.001 <= self.lockstep_s <= 2.0):
            raise ValueError("--lockstep needs --bus and a tick in [0.001, 2] s")

    def open(self, boots_first: bool = False) -> tuple[BusRecord | None, TickGate | None]:
        """The record on the run's bus (None without ``--bus``) and, in lockstep, the gate
        (``TickGate``'s ``boots_first`` for a firmware that boots on the physics' clock)."""
        if self.bus is None:
            return None, None
        lockstep = self.lockstep_s is not None
        record = BusRecord(self.bus, self.run, self.id, self.epoch_ns, lockstep=lockstep)
        gate = None
        if self.lockstep_s is not None:
            gate = TickGate(record, self.lockstep_s, self.offset_ne, boots_first=boots_first)
        return record, gate


class PhysicsServer:
    """What both firmware physics servers share: the run's record and gate, and their lifecycle
    (``stop`` from a signal handler, ``close`` once served). A server binds ``address`` and
    ``serve``s until stopped."""

    address: Address

    def __init__(self, record: BusRecord | None, gate: TickGate | None) -> None:
        self.record, self.gate = record, gate
        self.failures = 0
        """Messages or steps whose handling raised (each is counted, and the server goes on)."""
        self._running = True

    def serve(self, until: Callable[[], bool] = lambda: False) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        self._running = False
        if self.gate is not None:
            self.gate.stopping = True

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


Config = TypeVar("Config", bound=ArgvConfig)


def read_config(config_type: type[Config], argv: list[str]) -> Config | None:
    """The physics process's config from its command line; None (the reason printed) when refused."""
    try:
        config = config_type.from_namespace(parse_args(config_type.parser(), argv))
    except ConfigError as exc:
        print(f"vehicle: {exc}", file=sys.stderr)
        return None
    if getattr(config, "exit_with_parent", False):
        from contracts.lifecycle import exit_with_parent

        exit_with_parent()
    return config


def serve_physics(
    name: str,
    session: Frames,
    link: RunLinkOptions,
    server_of: Callable[[BusRecord | None, TickGate | None], PhysicsServer],
    up_line: Callable[[Address], str],
    duration_s: float | None,
    boots_first: bool = False,
) -> int:
    """A physics process's life: join the run (``link``), make its server, say ``up_line`` once it
    listens, serve until a signal or ``duration_s`` of physics time, and say its counts."""
    import signal

    try:
        record, gate = link.open(boots_first)
        server = server_of(record, gate)
    except (OSError, HarnessError) as exc:
        print(f"vehicle: cannot listen or join {link.bus}: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    print(f"{name}: {up_line(server.address)}", file=sys.stderr, flush=True)
    started = time.monotonic()
    with server:
        try:
            server.serve(until=lambda: duration_s is not None and session.physics.time_s >= duration_s)
        finally:
            if record is not None:
                record.close()
    counts = ", ".join(f"{k} {v}" for k, v in sorted(session.counts.items()))
    print(f"{name}: {counts or 'no frames'} in {time.monotonic() - started:.1f} s", file=sys.stderr)
    return 0
