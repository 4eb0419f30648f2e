"""Local NED <-> WGS-84 around a home point (azimuthal equidistant, as PX4's map projection),
in ``contracts.portable`` math: the same coordinates on every CPU.

``contracts.portable`` (numpy, numba) is imported by the conversions, not with this module: the
command lines import ``Home`` before they limit BLAS to one thread (``vehicles.cli.one_blas_thread``),
which works only before numpy loads.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_371_000.0
"""Mean Earth radius used by PX4's ``MapProjection``."""


@dataclass(frozen=True)
class Home:
    """The origin of the local frame: degrees and metres above mean sea level."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0
    """PX4 SITL's default home (Zurich)."""

    def __post_init__(self) -> None:
        if not (-90.0 < self.lat_deg < 90.0 and -180.0 <= self.lon_deg <= 180.0 and math.isfinite(self.alt_m)):
            raise ValueError(f"invalid home {self}")

    @functools.cached_property
    def _lat0(self) -> tuple[float, float]:
        """(sin, cos) of home's latitude: computed once."""
        from contracts.portable import cos, sin

        lat0 = math.radians(self.lat_deg)
        return sin(lat0), cos(lat0)

    def to_global(self, north: float, east: float, down: float) -> tuple[float, float, float]:
        """Local NED (m) -> (lat deg, lon deg, alt m AMSL)."""
        from contracts.portable import asin, atan2, cos, hypot, sin

        sin_lat0, cos_lat0 = self._lat0
        lon0 = math.radians(self.lon_deg)
        x, y = float(north) / EARTH_RADIUS_M, float(east) / EARTH_RADIUS_M
        c = hypot(x, y)
        if c < 1e-15:
            return self.lat_deg, self.lon_deg, self.alt_m - down
        sin_c, cos_c = sin(c), cos(c)
        lat = asin(cos_c * sin_lat0 + x * sin_c * cos_lat0 / c)
        lon = lon0 + atan2(y * sin_c, c * cos_lat0 * cos_c - x * sin_lat0 * sin_c)
        return math.degrees(lat), math.degrees(lon), self.alt_m - down

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) -> local NED (m)."""
        from contracts.portable import acos, cos, sin

        s0, c0 = self._lat0
        lon0 = math.radians(self.lon_deg)
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        s1, c1 = sin(lat), cos(lat)
        cos_dlon, sin_dlon = cos(lon - lon0), sin(lon - lon0)
        cos_d = max(-1.0, min(1.0, s0 * s1 + c0 * c1 * cos_dlon))
        c = acos(cos_d)
        k = c / sin(c) if c > 1e-15 else 1.0
        north = k * (c0 * s1 - s0 * c1 * cos_dlon)
        east = k * c1 * sin_dlon
        return north * EARTH_RADIUS_M, east * EARTH_RADIUS_M, self.alt_m - alt_m
