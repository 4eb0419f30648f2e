"""The limits an agent enforces before any setpoint leaves it: a geofence, a speed limit (and,
in the companion, a maximum altitude). A field user expects them from a companion computer
whatever its policy commands; each time one starts to bind, the agent records an event.

The geofence is a box of ``+-fence_m`` around the scenario frame's origin (the scenario's area
plus a margin). Each horizontal component of a command may carry the vehicle at most to the
side it heads for within ``LOOKAHEAD_S``: near the fence the vehicle slows (as PX4 and
ArduPilot brake at theirs), at the fence and beyond it the outward component is refused (zero);
the components back inside are kept, so a vehicle outside can always come home.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contracts import portable

LOOKAHEAD_S = 1.0
"""How far ahead a command is checked against the fence: about the time to brake at 4 m/s."""
GEOFENCE, SPEED_LIMIT, MAX_ALTITUDE = "geofence", "speed_limit", "max_altitude"


@dataclass(frozen=True)
class Limits:
    fence_m: tuple[float, float] | None = None
    """Half extents north and east of the fence around the origin, m; None: no fence."""
    speed_limit_mps: float | None = None
    """Fastest horizontal setpoint, m/s; None: no limit."""

    def apply(self, position_ne: np.ndarray, command_ne: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """(2,) position and (2,) command -> the command that may be sent, and the limits that
        changed it (``GEOFENCE``, ``SPEED_LIMIT``)."""
        command = np.array(command_ne, dtype=float)
        bound = []
        if self.speed_limit_mps is not None:
            speed = portable.hypot(float(command[0]), float(command[1]))
            if speed > self.speed_limit_mps:
                command *= self.speed_limit_mps / speed
                bound.append(SPEED_LIMIT)
        if self.fence_m is not None:
            direction = np.sign(command)
            room = np.asarray(self.fence_m) - direction * position_ne
            """Per axis: metres to the fence's side the command heads for (negative: beyond it)."""
            fastest = np.maximum(room, 0.0) / LOOKAHEAD_S
            over = np.abs(command) > fastest
            if over.any():
                command[over] = direction[over] * fastest[over]
                bound.append(GEOFENCE)
        return command, bound


def fence_for(size_m: tuple[float, float], margin_m: float) -> tuple[float, float]:
    """The fence of a scenario: its area (``size_m`` around the origin) plus ``margin_m``."""
    return (size_m[0] / 2 + margin_m, size_m[1] / 2 + margin_m)
