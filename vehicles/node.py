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

import math
import sys
import time
from dataclasses import dataclass

from harness import bus
from harness.recording import canonical_json
from vehicles.autopilot import NS
from vehicles.link import MavlinkLink
from vehicles.process import Vehicle, VehicleConfig

POLL_S = 0.2
"""Longest wait for a datagram before checking for a stop request (signals land in between)."""


@dataclass(frozen=True)
class BusOptions:
    """How a vehicle joins a run's bus."""

    endpoint: str
    """The run's Zenoh router, ``tcp/127.0.0.1:PORT``."""
    run: str
    """The run's key prefix: ``swarm/<run>/...``."""
    offset_ne: tuple[float, float] = (0.0, 0.0)
    """Where the vehicle's home is in the scenario frame (m north, east of the centre)."""
    lockstep_period_s: float | None = None
    """The tick of a lockstep run; None on the wall clock."""
    epoch_ns: int = 0
    """On the wall clock: the run's t = 0 (``time.time_ns()``); bus messages are stamped against it."""

    def __post_init__(self) -> None:
        if self.lockstep_period_s is not None and not 0.001 <= self.lockstep_period_s <= 2.0:
            raise ValueError(f"lockstep period must be in [0.001, 2] s, got {self.lockstep_period_s}")


class VehicleNode:
    """Owns the vehicle and its bus session; ``run`` serves until stopped."""

    def __init__(self, config: VehicleConfig, options: BusOptions) -> None:
        self.options = options
        self.keys = bus.Keys(options.run)
        self._in: list[bytes] = []
        self._out: list[bytes] = []
        self.vehicle = Vehicle(config, tap=self._tap)
        self._session = bus.open_session(options.endpoint)
        index = config.id
        self._truth = bus.Publisher(self._session, self.keys.vehicle(index, "truth"))
        self._raw_in = bus.Publisher(self._session, self.keys.vehicle(index, "mavlink/in"))
        self._raw_out = bus.Publisher(self._session, self.keys.vehicle(index, "mavlink/out"))
        self._token = bus.declare_alive(self._session, self.keys, "vehicle", index)
        self._next_truth_ns = 0
        self._truth_period_ns = int(round(NS / config.update_hz))

    def _tap(self, direction: str, data: bytes) -> None:
        (self._in if direction == "in" else self._out).append(data)

    @property
    def link(self) -> MavlinkLink:
        return self.vehicle.link

    def stop(self) -> None:
        self.vehicle.stop()

    def close(self) -> None:
        self._token.undeclare()
        self._session.close()

    def run(self, duration_s: float | None = None) -> None:
        try:
            if self.options.lockstep_period_s is None:
                self.vehicle.run(duration_s, after_step=self._after_wall_step)
            else:
                self._run_lockstep(duration_s)
        finally:
            self.close()

    # ------------------------------------------------------------------ lockstep
    def _run_lockstep(self, duration_s: float | None) -> None:
        v = self.vehicle
        period_ns = int(round(self.options.lockstep_period_s * NS))
        end_ns = math.inf if duration_s is None else duration_s * NS
        now = lockstep_start(v)
        self._publish(now)
        try:
            while not v.stopping and now < end_ns:
                if v.link.receive_one(v.handle, POLL_S):
                    now = lockstep_step(v, now, period_ns)
                    self._publish(now)
        finally:
            print(f"vehicle {v.config.id}: stopped at t={now / NS:.1f} s ({v.link.stats})", file=sys.stderr)
            v.link.close()

    # ------------------------------------------------------------------ wall clock
    def _after_wall_step(self, now_ns: int) -> None:
        if now_ns >= self._next_truth_ns:
            self._next_truth_ns = max(self._next_truth_ns + self._truth_period_ns, now_ns)
            self._publish(now_ns)
        else:
            self._publish_raw(self._stamp(now_ns))

    # ------------------------------------------------------------------ publishing
    def _stamp(self, now_ns: int) -> int:
        """Bus time: the tick in lockstep, the run's wall-clock time otherwise."""
        return now_ns if self.options.lockstep_period_s is not None else time.time_ns() - self.options.epoch_ns

    def _publish(self, now_ns: int) -> None:
        now_ns = self._stamp(now_ns)
        self._publish_raw(now_ns)
        self._truth.put(now_ns, canonical_json(truth(self.vehicle, now_ns, self.options.offset_ne)))

    def _publish_raw(self, now_ns: int) -> None:
        if self._in:
            for data in self._in:
                self._raw_in.put(now_ns, data)
            self._in.clear()
        if self._out:
            self._raw_out.put(now_ns, b"".join(self._out))
            self._out.clear()


def lockstep_start(vehicle: Vehicle) -> int:
    """Send the telemetry of t = 0 as one datagram; returns 0."""
    vehicle.step_to(0)
    vehicle.link.flush(always=True)
    return 0


def lockstep_step(vehicle: Vehicle, now_ns: int, period_ns: int) -> int:
    """After the agent's datagram of tick ``now_ns`` was handled: act on it from ``now_ns``,
    advance one tick and send that tick's telemetry as one datagram. Returns the new time."""
    vehicle.replan(now_ns)
    now_ns += period_ns
    vehicle.step_to(now_ns)
    vehicle.link.flush(always=True)
    return now_ns


def truth(vehicle: Vehicle, now_ns: int, offset_ne: tuple[float, float]) -> dict:
    """The ``vehicle/<i>/truth`` message: state in the scenario frame."""
    m, ap = vehicle.model, vehicle.autopilot
    p, v = m.position_ned[0, 0], m.velocity_ned[0, 0]
    return {
        "t_ns": now_ns,
        "position": [float(p[0]) + offset_ne[0], float(p[1]) + offset_ne[1], float(p[2])],
        "velocity": [float(x) for x in v],
        "attitude": [float(x) for x in m.attitude[0, 0]],
        "armed": ap.armed,
        "mode": ap.mode.name,
        "on_ground": ap.on_ground,
        "payload_kg": float(m.payload_kg.ravel()[0]),
    }
