"""The mission's navigator: which item is current, which leg the vehicle flies for it, and when
a leg is done. The autopilot flies the legs (``Autopilot._fly_leg``); this walks the list.

DO items are carried out when the walk reaches them (a speed change, a jump), then the walk goes
on to the next item that moves the vehicle. Sequence numbers are the list's own: ArduPilot's
list starts with home at 0, so its walk starts at 1.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from contracts.geo import Home
from contracts.units import NS
from vehicles.autopilot.mission_items import Item

M = mavlink


class LegKind(enum.Enum):
    TAKEOFF = "takeoff"
    GOTO = "goto"
    """To a point, then hold there ``hold_s`` (inf: until told otherwise)."""
    LAND = "land"
    RTL = "rtl"


@dataclass(frozen=True)
class Leg:
    seq: int
    kind: LegKind
    point: tuple[float, float, float]
    """Local NED, m; for a landing, the point above which it descends."""
    hold_s: float = 0.0
    radius_m: float = 0.0
    """Acceptance radius; 0: the persona's default (NAV_ACC_RAD, WPNAV_RADIUS)."""


NAMES = {
    M.MAV_CMD_NAV_WAYPOINT: "WP",
    M.MAV_CMD_NAV_LOITER_UNLIM: "LoitUnlim",
    M.MAV_CMD_NAV_LOITER_TIME: "LoitTime",
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL",
    M.MAV_CMD_NAV_LAND: "Land",
    M.MAV_CMD_NAV_TAKEOFF: "Takeoff",
}
"""ArduPilot's names in its "Mission: N name" text."""


class Navigator:
    """Walks one checked mission list (``mission_items.check_list`` passed)."""

    def __init__(self, items: tuple[Item, ...], home: Home, first: int, radius_from_item: bool) -> None:
        """``first``: the first item flown (1 where item 0 is home). ``radius_from_item``: a
        waypoint's param2 is its acceptance radius (PX4; ArduPilot ignores it)."""
        self.items = items
        self.home = home
        self.first = first
        self.radius_from_item = radius_from_item
        self.current = first
        self.speed: float | None = None
        """A DO_CHANGE_SPEED's horizontal speed, m/s; None: the persona's cruise speed."""
        self.reached: deque[int] = deque(maxlen=64)
        """Items reached since the vehicle last sent MISSION_ITEM_REACHED."""
        self.reached_count = 0
        """Items reached since the walk began."""
        self.started: deque[int] = deque(maxlen=64)
        """NAV items begun since the vehicle last announced them."""
        self._leg: Leg | None = None
        self._arrived_ns: int | None = None
        self._jumps: dict[int, int] = {}

    @property
    def finished(self) -> bool:
        return self.current >= len(self.items)

    def set_current(self, seq: int) -> bool:
        """Go on from item ``seq`` (MISSION_SET_CURRENT); False when there is no such item."""
        if not self.first <= seq < len(self.items):
            return False
        self.current, self._leg, self._arrived_ns = seq, None, None
        return True

    def leg(self, here: tuple[float, float, float]) -> Leg | None:
        """The leg of the current item (DO items before it done first), or None when finished."""
        if self._leg is not None:
            return self._leg
        steps = 0
        while not self.finished and self.items[self.current].command not in NAMES:
            self._do(self.items[self.current])
            steps += 1
            if steps > 10 * len(self.items) + 10:  # jumps that loop with no movement between them
                self.current = len(self.items)
        if self.finished:
            return None
        self._leg = self._make_leg(self.current, self.items[self.current], here)
        self.started.append(self.current)
        return self._leg

    @property
    def current_leg(self) -> Leg | None:
        """The leg being flown, once ``leg`` has made it."""
        return self._leg

    def arrived(self, now_ns: int) -> bool:
        """The vehicle is at the current leg's point: True once its hold time has passed, then
        the walk moves on."""
        leg = self._leg
        if leg is None:
            return False
        if self._arrived_ns is None:
            self._arrived_ns = now_ns
            self.reached.append(leg.seq)
            self.reached_count += 1
        if (now_ns - self._arrived_ns) / NS < leg.hold_s:
            return False
        self.advance()
        return True

    def advance(self) -> None:
        self.current += 1
        self._leg, self._arrived_ns = None, None

    def _do(self, item: Item) -> None:
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED:
            speed = item.params[1]
            if speed > 0:
                self.speed = speed
            elif speed == -2:
                self.speed = None
        elif item.command == M.MAV_CMD_DO_JUMP:
            left = self._jumps.setdefault(self.current, int(item.params[1]))
            if left != 0:
                self._jumps[self.current] = left - 1 if left > 0 else -1
                self.current = int(item.params[0])
                return
        self.current += 1

    def _make_leg(self, seq: int, item: Item, here: tuple[float, float, float]) -> Leg:
        point = item.local(self.home)
        north, east = (here[0], here[1]) if item.here else (point[0], point[1])
        if item.command == M.MAV_CMD_NAV_TAKEOFF:
            return Leg(seq, LegKind.TAKEOFF, (here[0], here[1], point[2]))
        if item.command == M.MAV_CMD_NAV_LAND:
            return Leg(seq, LegKind.LAND, (north, east, here[2]))
        if item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return Leg(seq, LegKind.RTL, here)
        hold = {
            M.MAV_CMD_NAV_WAYPOINT: item.params[0],
            M.MAV_CMD_NAV_LOITER_TIME: item.params[0],
            M.MAV_CMD_NAV_LOITER_UNLIM: math.inf,
        }[item.command]
        radius = item.params[1] if self.radius_from_item and item.command == M.MAV_CMD_NAV_WAYPOINT else 0.0
        return Leg(seq, LegKind.GOTO, (north, east, point[2]), hold, radius)


__all__ = ["NAMES", "Leg", "LegKind", "Navigator"]
