"""Mission items: what an upload may hold, checked at the edge, and where each item points.

An item is kept as MISSION_ITEM_INT carries it (latitude and longitude in 1e-7 degrees), so a
download returns exactly what was uploaded. ``check`` gives the MISSION_ACK result that refuses
an item (the firmware's codes: unsupported command or frame, the invalid parameter's number).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from contracts import portable
from contracts.geo import Home

M = mavlink
MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
MISSION_TYPES = (MISSION, FENCE, RALLY)
MAX_ITEMS = 500
"""The most items of one type a vehicle stores (an upload of more gets NO_SPACE)."""
MAX_DISTANCE_M = 1_000_000.0
"""The farthest an item may lie from home: beyond any flight of a multirotor. Both firmwares take a
mission whose first waypoint is 50 km away (PX4 v1.16.2 even starts it; tests/conformance,
"mission"), and so do the personas."""
MAX_ALTITUDE_M = 1000.0
"""The highest an item may lie above home."""

NAV_COMMANDS = frozenset(
    {
        M.MAV_CMD_NAV_WAYPOINT,
        M.MAV_CMD_NAV_LOITER_UNLIM,
        M.MAV_CMD_NAV_LOITER_TIME,
        M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        M.MAV_CMD_NAV_LAND,
        M.MAV_CMD_NAV_TAKEOFF,
    }
)
"""Commands that move the vehicle, flown one after another."""
DO_COMMANDS = frozenset({M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_JUMP})
"""Commands done at once when the mission reaches them."""
FENCE_COMMANDS = frozenset(
    {
        M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    }
)
COMMANDS = {MISSION: NAV_COMMANDS | DO_COMMANDS, FENCE: FENCE_COMMANDS, RALLY: frozenset({M.MAV_CMD_NAV_RALLY_POINT})}
GLOBAL_FRAMES = frozenset(
    {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
)
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
POSITIONLESS = frozenset({M.MAV_CMD_NAV_RETURN_TO_LAUNCH}) | DO_COMMANDS
"""Commands whose x, y, z mean nothing: any frame, any value."""


@dataclass(frozen=True)
class Item:
    """One stored item (MISSION_ITEM_INT's fields, less the addressing and the sequence)."""

    command: int
    frame: int
    params: tuple[float, float, float, float]
    x: int
    """Latitude, 1e-7 degrees (0 with ``y`` 0: where the vehicle is, when it gets there)."""
    y: int
    """Longitude, 1e-7 degrees."""
    z: float
    """Altitude, m: above home in the relative frames, above mean sea level otherwise."""
    autocontinue: int = 1

    @classmethod
    def from_message(cls, msg: mavlink.MAVLink_message) -> Item:
        """From MISSION_ITEM_INT, or the float MISSION_ITEM (degrees, rounded to 1e-7)."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            x = round(x * 1e7) if math.isfinite(x) and abs(x) <= 1000 else 2**31
            y = round(y * 1e7) if math.isfinite(y) and abs(y) <= 1000 else 2**31
        params = (msg.param1, msg.param2, msg.param3, msg.param4)
        return cls(msg.command, msg.frame, params, int(x), int(y), msg.z, msg.autocontinue)

    def int_message(
        self, mav: mavlink.MAVLink, target: tuple[int, int], seq: int, mission_type: int, current: bool
    ) -> mavlink.MAVLink_message:
        return mav.mission_item_int_encode(
            *target, seq, self.frame, self.command, int(current), self.autocontinue, *self.params,
            self.x, self.y, self.z, mission_type,
        )  # fmt: skip

    def float_message(
        self, mav: mavlink.MAVLink, target: tuple[int, int], seq: int, mission_type: int, current: bool
    ) -> mavlink.MAVLink_message:
        return mav.mission_item_encode(
            *target, seq, self.frame, self.command, int(current), self.autocontinue, *self.params,
            self.x / 1e7, self.y / 1e7, self.z, mission_type,
        )  # fmt: skip

    @property
    def here(self) -> bool:
        """No position given: the vehicle's own, when the item starts (ArduPilot's 0, 0)."""
        return self.x == 0 and self.y == 0

    def local(self, home: Home) -> tuple[float, float, float]:
        """The item's point in home's local NED frame (m)."""
        alt = self.z + home.alt_m if self.frame in RELATIVE_FRAMES else self.z
        return home.to_local(self.x / 1e7, self.y / 1e7, alt)


def check(item: Item, mission_type: int, home: Home) -> int | None:
    """The MAV_MISSION_RESULT that refuses ``item`` as part of a ``mission_type`` list, or None."""
    if item.command not in COMMANDS[mission_type]:
        return M.MAV_MISSION_UNSUPPORTED
    if item.command in POSITIONLESS:
        return _check_do(item)
    if item.frame not in GLOBAL_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    for number, value in enumerate(item.params[:3]):
        if not math.isfinite(value):
            return M.MAV_MISSION_INVALID_PARAM1 + number
    if not -90e7 <= item.x <= 90e7:
        return M.MAV_MISSION_INVALID_PARAM5_X
    if not -180e7 <= item.y <= 180e7:
        return M.MAV_MISSION_INVALID_PARAM6_Y
    if not math.isfinite(item.z):
        return M.MAV_MISSION_INVALID_PARAM7
    if item.command in FENCE_COMMANDS:
        return _check_fence(item)
    return _check_place(item, home)


def _check_do(item: Item) -> int | None:
    if item.command == M.MAV_CMD_DO_CHANGE_SPEED and not math.isfinite(item.params[1]):
        return M.MAV_MISSION_INVALID_PARAM2
    if item.command == M.MAV_CMD_DO_JUMP:
        target, repeat = item.params[0], item.params[1]
        if not (math.isfinite(target) and target >= 0 and target == int(target)):
            return M.MAV_MISSION_INVALID_PARAM1
        if not (math.isfinite(repeat) and repeat >= -1 and repeat == int(repeat)):
            return M.MAV_MISSION_INVALID_PARAM2
    return None


def _check_fence(item: Item) -> int | None:
    p1 = item.params[0]
    circle = item.command in (M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
    if circle and not 0 < p1 <= MAX_DISTANCE_M:
        return M.MAV_MISSION_INVALID_PARAM1
    if not circle and not (3 <= p1 <= MAX_ITEMS and p1 == int(p1)):
        return M.MAV_MISSION_INVALID_PARAM1
    return None


def _check_place(item: Item, home: Home) -> int | None:
    if item.params[0] < 0 and item.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME):
        return M.MAV_MISSION_INVALID_PARAM1
    if item.params[1] < 0 and item.command == M.MAV_CMD_NAV_WAYPOINT:
        return M.MAV_MISSION_INVALID_PARAM2
    north, east, down = item.local(home)
    if item.here:
        north = east = 0.0
    if not portable.hypot(north, east) <= MAX_DISTANCE_M:
        return M.MAV_MISSION_INVALID_PARAM5_X
    if not -MAX_ALTITUDE_M <= down <= MAX_ALTITUDE_M:
        return M.MAV_MISSION_INVALID_PARAM7
    return None


def check_list(items: list[Item], mission_type: int) -> str | None:
    """Why a whole list is refused (a polygon missing vertices, a jump out of the list), or None."""
    i = 0
    while i < len(items):
        item = items[i]
        if mission_type == FENCE and item.command in (
            M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        ):
            n = int(item.params[0])
            group = items[i : i + n]
            if len(group) < n or any(g.command != item.command or int(g.params[0]) != n for g in group):
                return f"fence polygon at item {i} lacks its {n} vertices"
            i += n
            continue
        if item.command == M.MAV_CMD_DO_JUMP and not 0 <= int(item.params[0]) < len(items):
            return f"jump at item {i} to item {int(item.params[0])}, which does not exist"
        i += 1
    return None


__all__ = ["COMMANDS", "FENCE", "MAX_ITEMS", "MISSION", "MISSION_TYPES", "RALLY", "Item", "check", "check_list"]
