"""The faults a scenario scripts inside a process, and the deterministic impairment of a link.

The timeline's process faults (kill, freeze) are the harness's doing, by signals. The others act
inside a process at a simulated time, from a ``FaultPlan`` on its command line, so that a lockstep
run with faults is as repeatable as one without:

- ``LinkFault``: a link loses a share of its frames and delays the rest: a vehicle's MAVLink link
  (both directions, in the vehicle process), or an agent's radio (the neighbour states it sends
  and hears: the harness's medium in lockstep, the agent process on the wall clock);
- ``GpsLoss``: a vehicle's position estimate goes bad;
- ``BatteryFault``: a vehicle's battery falls to a level.

Which frame is lost is decided by ``Impairment``: a seeded ``random.Random`` drawn once per
frame while a fault is active, in the frames' own order. The draws are Python's Mersenne
Twister, the same on every machine.
"""

from __future__ import annotations

import heapq
import json
import math
import random
from dataclasses import asdict, dataclass
from typing import Any, Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class Window:
    """A stretch of simulated time: from ``start_ns`` until ``end_ns`` (None: to the end)."""

    start_ns: int
    end_ns: int | None = None

    def __post_init__(self) -> None:
        if self.start_ns < 0 or (self.end_ns is not None and self.end_ns <= self.start_ns):
            raise ValueError(f"a fault's window must start at >= 0 and end after it starts, got {self}")

    def holds(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns and (self.end_ns is None or t_ns < self.end_ns)


@dataclass(frozen=True)
class LinkFault:
    """A degraded link during ``window``: each frame is lost with probability ``drop``, and the
    others arrive ``delay_ns`` late. ``drop`` = 1 cuts the link."""

    window: Window
    drop: float = 0.0
    delay_ns: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.drop) and 0.0 <= self.drop <= 1.0):
            raise ValueError(f"a link fault's drop must be in [0, 1], got {self.drop}")
        if not 0 <= self.delay_ns <= 60 * 10**9:
            raise ValueError(f"a link fault's delay must be in [0, 60] s, got {self.delay_ns} ns")


@dataclass(frozen=True)
class GpsLoss:
    """No GPS during ``window``: the position estimate goes bad."""

    window: Window


@dataclass(frozen=True)
class BatteryFault:
    """At ``at_ns`` the battery falls to ``remaining`` (0..1 of its capacity), and drains on from there."""

    at_ns: int
    remaining: float

    def __post_init__(self) -> None:
        if self.at_ns < 0 or not (math.isfinite(self.remaining) and 0.0 <= self.remaining <= 1.0):
            raise ValueError(f"a battery fault needs at_ns >= 0 and remaining in [0, 1], got {self}")


@dataclass(frozen=True)
class FaultPlan:
    """The faults one process plays, in simulated time; empty by default."""

    link: tuple[LinkFault, ...] = ()
    gps: tuple[GpsLoss, ...] = ()
    battery: tuple[BatteryFault, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.link or self.gps or self.battery)

    def gps_lost(self, t_ns: int) -> bool:
        return any(g.window.holds(t_ns) for g in self.gps)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> FaultPlan:
        """The plan ``to_json`` wrote; ``ValueError`` naming what is wrong with anything else."""
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ValueError(f"faults: not JSON: {exc}") from None
        if not isinstance(data, dict) or set(data) - {"link", "gps", "battery"}:
            raise ValueError("faults: expected an object with link, gps and battery lists")
        try:
            return cls(
                link=tuple(
                    LinkFault(_window(f["window"]), _number(f["drop"]), _integer(f["delay_ns"]))
                    for f in _list(data, "link")
                ),
                gps=tuple(GpsLoss(_window(f["window"])) for f in _list(data, "gps")),
                battery=tuple(
                    BatteryFault(_integer(f["at_ns"]), _number(f["remaining"])) for f in _list(data, "battery")
                ),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"faults: a malformed entry ({exc!r})") from None


def _list(data: dict, key: str) -> list[dict]:
    value = data.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ValueError(f"faults: {key} must be a list of objects")
    return value


def _window(w: Any) -> Window:
    end = w["end_ns"]
    return Window(_integer(w["start_ns"]), None if end is None else _integer(end))


def _integer(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"expected an integer, got {v!r}")
    return v


def _number(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise TypeError(f"expected a number, got {v!r}")
    return float(v)


class Impairment:
    """Each frame's fate on a link with faults: lost, or delivered at a time.

    Args:
        faults: the link's faults (the latest that holds at a time applies).
        seed: names the random stream (a run's seed, the link, the direction).
    """

    def __init__(self, faults: tuple[LinkFault, ...], seed: str) -> None:
        self.faults = faults
        self._rng = random.Random(seed)
        self.dropped = 0

    def fate(self, t_ns: int) -> int | None:
        """When a frame sent at ``t_ns`` arrives; None: it is lost."""
        fault = next((f for f in reversed(self.faults) if f.window.holds(t_ns)), None)
        if fault is None:
            return t_ns
        if fault.drop > 0.0 and self._rng.random() < fault.drop:
            self.dropped += 1
            return None
        return t_ns + fault.delay_ns


class DelayLine(Generic[T]):
    """Items held until their arrival time, handed out in arrival order (ties: first in, first out)."""

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, T]] = []
        self._count = 0

    def __len__(self) -> int:
        return len(self._heap)

    def put(self, arrive_ns: int, item: T) -> None:
        heapq.heappush(self._heap, (arrive_ns, self._count, item))
        self._count += 1

    def due(self, t_ns: int) -> list[T]:
        """The items that have arrived by ``t_ns``, taken out."""
        out = []
        while self._heap and self._heap[0][0] <= t_ns:
            out.append(heapq.heappop(self._heap)[2])
        return out


class ImpairedLink(Generic[T]):
    """An ``Impairment`` and its ``DelayLine`` together: ``send`` items in, ``arrived`` ones out."""

    def __init__(self, faults: tuple[LinkFault, ...], seed: str) -> None:
        self.impairment = Impairment(faults, seed)
        self.line: DelayLine[T] = DelayLine()

    def send(self, t_ns: int, item: T) -> None:
        arrive = self.impairment.fate(t_ns)
        if arrive is not None:
            self.line.put(arrive, item)

    def arrived(self, t_ns: int) -> list[T]:
        return self.line.due(t_ns)
