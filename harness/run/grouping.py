"""How many vehicles (and their agents) one process serves: ``swarm run --group auto``, the default.

A process each is the fidelity path (each vehicle its own process and MAVLink endpoint, as real
firmware is), and it is kept while there are no more vehicles than cores. Beyond that, per-process
costs (a Python main thread, a Zenoh session, the wake-ups of every tick) dominate, and K vehicles
stepped as one batch in one process cost little more than one: docs/benchmarks.md measured 50
vehicles at 1.5x a process each and 5.1x grouped by 25 on 2 cores. So auto groups the swarm into
as many vehicle processes as the machine has cores (and as many agent processes), and runs a
process each where it cannot group: on the wall clock, across hosts, and with firmware or
autopilots in the swarm.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

AUTO = "auto"
"""``--group auto``: chosen by ``choose``."""


@dataclass(frozen=True)
class Grouping:
    """The group size a run uses, and why (the run's first line and its summary say both)."""

    size: int
    why: str

    def to_summary(self) -> dict[str, int | str]:
        return {"size": self.size, "why": self.why}


def usable_cores() -> int:
    """The cores this process may run on (its affinity, which containers and ``taskset`` narrow)."""
    return max(1, len(os.sched_getaffinity(0)))


def choose(vehicles: int, cores: int, cannot_group: str | None = None) -> Grouping:
    """The group size for ``vehicles`` on ``cores``; ``cannot_group``: why this run serves one
    vehicle per process whatever its size (None: it may group)."""
    if cannot_group is not None:
        return Grouping(1, f"a process each: {cannot_group}")
    if vehicles <= cores:
        return Grouping(1, f"a process each: {vehicles} vehicles on {cores} cores")
    size = -(-vehicles // cores)
    processes = -(-vehicles // size)
    where = f"{processes} vehicle and {processes} agent processes on {cores} cores"
    return Grouping(size, f"grouped by {size}: {vehicles} vehicles in {where}")


def parse_group(text: str) -> int | None:
    """``--group``'s value: ``auto`` (None) or a size >= 1."""
    if text == AUTO:
        return None
    try:
        size = int(text)
    except ValueError:
        raise ValueError(f"--group takes 'auto' or a number of vehicles per process, not {text!r}") from None
    if size < 1:
        raise ValueError(f"--group must be >= 1 (or auto), got {size}")
    return size
