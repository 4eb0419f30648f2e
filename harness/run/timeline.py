"""The scenario's timeline during a run: its events (new targets, payload drops) fired in file
order, at their times or on arrival, and the targets they leave each vehicle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.scenario import TimelineEvent
from contracts.units import NS


@dataclass
class Timeline:
    """The scenario's events, fired in file order; arrival = all listed vehicles within the goal radius."""

    events: tuple[TimelineEvent, ...]
    targets: np.ndarray
    """(N, 2) current targets."""
    fired: int = 0

    @property
    def done(self) -> bool:
        return self.fired == len(self.events)

    def fire(self, t_ns: int, distance: np.ndarray | None, goal_radius_m: float, started: bool) -> list[TimelineEvent]:
        """The events due at ``t_ns``, given the (N,) distances to the targets of this tick. An
        arrival at targets that an event of this very call changed is an arrival at the new
        targets, so it waits for a tick that measured them (the swarm flies leg after leg)."""
        out: list[TimelineEvent] = []
        retargeted: set[int] = set()
        while not self.done:
            e = self.events[self.fired]
            if e.at_s is not None:
                due = t_ns >= e.at_s * NS
            else:
                due = (
                    started
                    and distance is not None
                    and not retargeted.intersection(e.vehicles)
                    and bool((distance[list(e.vehicles)] <= goal_radius_m).all())
                )
            if not due:
                break
            self.fired += 1
            for i, target in zip(e.vehicles, e.targets):
                self.targets[i] = target
            retargeted.update(e.vehicles if e.targets else ())
            out.append(e)
        return out
