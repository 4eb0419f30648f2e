"""The geofence: the zones of an uploaded fence list and the firmware's own limits (a circle about
home, a ceiling), and which of them a position breaches.

Plain Python arithmetic and comparisons only, so that a breach happens at the same step on every
CPU (it changes what the vehicle flies).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from contracts.geo import Home
from vehicles.autopilot.mission_items import Item

M = mavlink


class Breach(enum.Enum):
    """What was crossed; the values are FENCE_STATUS's breach_type (FENCE_BREACH)."""

    CEILING = M.FENCE_BREACH_MAXALT
    BOUNDARY = M.FENCE_BREACH_BOUNDARY
    """A polygon or a circle, uploaded or about home."""


class FenceType(enum.IntFlag):
    """ArduPilot's FENCE_TYPE bits (PX4 applies all of them)."""

    ALT_MAX = 1
    CIRCLE = 2
    POLYGON = 4


@dataclass(frozen=True)
class Zone:
    """A polygon (``vertices``, local north and east, m) or a circle (``centre``, ``radius``)."""

    inclusion: bool
    vertices: tuple[tuple[float, float], ...] = ()
    centre: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0

    def contains(self, north: float, east: float) -> bool:
        if not self.vertices:
            dn, de = north - self.centre[0], east - self.centre[1]
            return dn * dn + de * de <= self.radius * self.radius
        inside = False
        vs = self.vertices
        for (n1, e1), (n2, e2) in zip(vs, vs[1:] + vs[:1]):
            if (e1 > east) != (e2 > east) and north < n1 + (east - e1) * (n2 - n1) / (e2 - e1):
                inside = not inside
        return inside


def zones(items: Sequence[Item], home: Home) -> tuple[Zone, ...]:
    """The zones of a checked fence list (``mission_items.check_list`` passed)."""
    out: list[Zone] = []
    i = 0
    while i < len(items):
        item = items[i]
        inclusion = item.command in (
            M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        )
        if item.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            north, east, _ = item.local(home)
            out.append(Zone(inclusion, centre=(north, east), radius=item.params[0]))
            i += 1
            continue
        n = int(item.params[0])
        vertices = tuple((p[0], p[1]) for p in (v.local(home) for v in items[i : i + n]))
        out.append(Zone(inclusion, vertices=vertices))
        i += n
    return tuple(out)


@dataclass(frozen=True)
class Geofence:
    """Everything that bounds the vehicle now: uploaded zones and the persona's parameters."""

    zones: tuple[Zone, ...] = ()
    radius_m: float = 0.0
    """About home; 0 none."""
    ceiling_m: float = 0.0
    """Above home; 0 none."""
    types: FenceType = FenceType.ALT_MAX | FenceType.CIRCLE | FenceType.POLYGON
    union: bool = True
    """Inside any inclusion zone is inside (PX4); False: inside all of them (ArduPilot's default)."""
    home_ne: tuple[float, float] = (0.0, 0.0)
    """Home (local north, east, m): the circle's centre."""

    @property
    def defined(self) -> bool:
        return bool(
            (self.zones and FenceType.POLYGON in self.types)
            or (self.radius_m > 0 and FenceType.CIRCLE in self.types)
            or (self.ceiling_m > 0 and FenceType.ALT_MAX in self.types)
        )

    def breach(self, north: float, east: float, down: float) -> Breach | None:
        """What the point (local NED, m) lies outside of, or None."""
        if FenceType.ALT_MAX in self.types and self.ceiling_m > 0 and -down > self.ceiling_m:
            return Breach.CEILING
        dn, de = north - self.home_ne[0], east - self.home_ne[1]
        if FenceType.CIRCLE in self.types and self.radius_m > 0 and dn * dn + de * de > self.radius_m**2:
            return Breach.BOUNDARY
        if FenceType.POLYGON in self.types and self.zones:
            inclusions = [z for z in self.zones if z.inclusion]
            inside = [z.contains(north, east) for z in inclusions]
            if inclusions and not (any(inside) if self.union else all(inside)):
                return Breach.BOUNDARY
            if any(z.contains(north, east) for z in self.zones if not z.inclusion):
                return Breach.BOUNDARY
        return None


__all__ = ["Breach", "FenceType", "Geofence", "Zone", "zones"]
