"""Flying a mission (PX4 AUTO.MISSION, ArduPilot AUTO): the navigator's legs turned into
references by the autopilot's guidance (``Autopilot.goto`` and friends).

A mission starts when the vehicle is armed in the mode (PX4), or when MISSION_START comes or the
vehicle enters the mode flying (ArduPilot; ``AUTO_OPTIONS`` bit 1 starts it on arming). When the
list is done the vehicle holds where it is, still in the mode, as both firmwares do.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from contracts import portable
from vehicles.autopilot.navigator import NAMES, Leg, LegKind, Navigator
from vehicles.autopilot.personas import Persona
from vehicles.autopilot.settings import AutopilotSettings

M = mavlink
ALT_ACCEPTANCE_M = 0.8
"""A leg's point is reached within this height (PX4 NAV_MC_ALT_RAD)."""


class Guidance(Protocol):
    """What the mission reaches of the autopilot (``vehicles.autopilot.flight.Autopilot``)."""

    persona: Persona
    settings: AutopilotSettings
    now_ns: int
    armed: bool

    @property
    def position(self) -> np.ndarray: ...

    @property
    def on_ground(self) -> bool: ...

    def say(self, severity: int, text: str) -> None: ...

    def goto(self, point: np.ndarray, speed: float) -> np.ndarray:
        """Velocity reference (3,) toward ``point``, horizontal speed at most ``speed``."""

    def descend(self, point: np.ndarray) -> np.ndarray:
        """Velocity reference (3,) of a landing above ``point``'s north and east."""

    def return_to_launch(self) -> tuple[int, str | None]: ...


class MissionMode:
    """The mission list of a vehicle and the flying of it."""

    def __init__(self, guidance: Guidance) -> None:
        self.g = guidance
        self.navigator: Navigator | None = None
        self.running = False
        self._hold: np.ndarray | None = None
        """Where the vehicle waits: before the start and after the end."""

    def load(self, navigator: Navigator | None) -> None:
        """A new list (None: cleared). A mission in flight stops and holds."""
        self.navigator, self.running, self._hold = navigator, False, None

    @property
    def flyable(self) -> bool:
        nav = self.navigator
        return nav is not None and len(nav.items) > nav.first

    def start(self, first: int | None = None) -> bool:
        """Run from ``first`` (default: the current item); False when there is nothing to fly."""
        nav = self.navigator
        if nav is None or not self.flyable or (first is not None and not nav.set_current(first)):
            return False
        if nav.finished:
            nav.set_current(nav.first)
        self.running, self._hold = True, None
        return True

    def stop(self) -> None:
        self.running, self._hold = False, None

    @property
    def landing(self) -> bool:
        """The current leg is a landing (its touchdown disarms)."""
        nav = self.navigator
        leg = nav.current_leg if nav is not None and self.running else None
        return leg is not None and leg.kind is LegKind.LAND

    def touched_down(self) -> None:
        """The landing leg is done: the vehicle disarmed on the ground."""
        nav = self.navigator
        if nav is not None and self.landing:
            self._arrive(nav)
        self.running = False

    def velocity(self) -> np.ndarray:
        """The velocity reference (3,) of this update."""
        nav = self.navigator
        here = self.g.position
        leg = nav.leg((float(here[0]), float(here[1]), float(here[2]))) if nav and self.running else None
        if nav is None or leg is None:
            if nav is not None and self.running and nav.finished:
                self._finish()
            if self._hold is None:
                self._hold = here.copy()
            return self.g.goto(self._hold, self.g.settings.cruise_speed)
        self._announce(nav)
        return self._fly(nav, leg)

    def _fly(self, nav: Navigator, leg: Leg) -> np.ndarray:
        point = np.array(leg.point)
        here = self.g.position
        if leg.kind is LegKind.RTL:
            self._arrive(nav)
            self.running = False
            self.g.return_to_launch()
            return self.g.goto(here, 0.0)
        if leg.kind is LegKind.LAND:
            if _horizontal(point - here) > self._radius(leg):
                return self.g.goto(np.array([point[0], point[1], here[2]]), self._speed(nav))
            return self.g.descend(point)
        if leg.kind is LegKind.TAKEOFF and -here[2] >= -point[2] - ALT_ACCEPTANCE_M:
            self._arrive(nav)  # already as high: done at once, as both firmwares do
            return self.g.goto(here, 0.0)
        if _horizontal(point - here) <= self._radius(leg) and abs(point[2] - here[2]) <= ALT_ACCEPTANCE_M:
            self._arrive(nav)
        return self.g.goto(point, self._speed(nav))

    def _arrive(self, nav: Navigator) -> None:
        """At the leg's point (ArduPilot says "Reached command #N" when it first gets there)."""
        before = nav.reached_count
        nav.arrived(self.g.now_ns)
        if nav.reached_count > before and self.g.persona.name == "ardupilot":
            self.g.say(M.MAV_SEVERITY_INFO, f"Reached command #{nav.reached[-1]}")

    def _radius(self, leg: Leg) -> float:
        return leg.radius_m if leg.radius_m > 0 else self.g.settings.acceptance_radius_m

    def _speed(self, nav: Navigator) -> float:
        return self.g.settings.cruise_speed if nav.speed is None else nav.speed

    def _announce(self, nav: Navigator) -> None:
        """ArduPilot's "Mission: N name" as each item begins (the vehicle reports what is reached)."""
        while nav.started:
            seq = nav.started.popleft()
            if self.g.persona.name == "ardupilot":
                self.g.say(M.MAV_SEVERITY_INFO, f"Mission: {seq} {NAMES[nav.items[seq].command]}")

    def _finish(self) -> None:
        self.running = False
        text = "Mission finished, loitering" if self.g.persona.name == "px4" else "Mission complete"
        self.g.say(M.MAV_SEVERITY_INFO, text)


def _horizontal(v: np.ndarray) -> float:
    return portable.hypot(float(v[0]), float(v[1]))


__all__ = ["ALT_ACCEPTANCE_M", "Guidance", "MissionMode"]
