"""The Earth's magnetic field at home, from the world magnetic model tables that PX4 ships.

PX4's estimator checks the magnetometer against its own table of the World Magnetic Model
(``src/lib/world_magnetic_model/geo_magnetic_tables.hpp``: declination, inclination and total
intensity on a 10 degree grid). A simulated magnetometer that reads the field of those very
tables agrees with what PX4 expects wherever its home is. ``magnetic_tables.json`` holds them, made
by a documented command from PX4's source::

    python -m vehicles.firmware_physics.magnetic PX4_SOURCE/src/lib/world_magnetic_model/geo_magnetic_tables.hpp

``field_ned`` interpolates them as PX4's ``get_table_data`` does (bilinear between the four grid
points around the position), in plain float arithmetic.
"""

from __future__ import annotations

import functools
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

TABLES = Path(__file__).with_name("magnetic_tables.json")
RES_DEG, MIN_LAT, MAX_LAT, MIN_LON, MAX_LON = 10.0, -90.0, 90.0, -180.0, 180.0
"""The grid of PX4's tables (``SAMPLING_RES``, ``SAMPLING_MIN_LAT`` ...)."""
NAMES = {"declination": "DECLINATION", "inclination": "INCLINATION", "totalintensity": "TOTALINTENSITY"}
"""Each table, and the infix of its scale's name (``WMM_<INFIX>_SCALE_TO_...``)."""


@dataclass(frozen=True)
class MagneticTables:
    """PX4's tables: each a (19, 37) grid of scaled integers, latitude -90 to 90 by rows,
    longitude -180 to 180 by columns."""

    model: str
    """The model and epoch the tables were made from (``WMM-2020, 2024.41257``)."""
    declination: tuple[tuple[int, ...], ...]
    declination_scale_deg: float
    inclination: tuple[tuple[int, ...], ...]
    inclination_scale_deg: float
    totalintensity: tuple[tuple[int, ...], ...]
    totalintensity_scale_nt: float

    def lookup(self, table: tuple[tuple[int, ...], ...], lat_deg: float, lon_deg: float) -> float:
        """The table's bilinear interpolation at a position (unscaled), as PX4's ``get_table_data``."""
        lat = min(max(lat_deg, MIN_LAT), MAX_LAT)
        lon = lon_deg - 360.0 if lon_deg > MAX_LON else lon_deg + 360.0 if lon_deg < MIN_LON else lon_deg
        lat0 = min(max(math.floor(lat / RES_DEG) * RES_DEG, MIN_LAT), MAX_LAT - RES_DEG)
        lon0 = min(max(math.floor(lon / RES_DEG) * RES_DEG, MIN_LON), MAX_LON - RES_DEG)
        i, j = int((lat0 - MIN_LAT) / RES_DEG), int((lon0 - MIN_LON) / RES_DEG)
        sw, se, ne, nw = table[i][j], table[i][j + 1], table[i + 1][j + 1], table[i + 1][j]
        lat_scale = min(max((lat - lat0) / RES_DEG, 0.0), 1.0)
        lon_scale = min(max((lon - lon0) / RES_DEG, 0.0), 1.0)
        low = lon_scale * (se - sw) + sw
        high = lon_scale * (ne - nw) + nw
        return lat_scale * (high - low) + low

    def field_ned(self, lat_deg: float, lon_deg: float) -> tuple[float, float, float]:
        """The field at a position: north, east, down, gauss."""
        from contracts.portable import cos, sin

        declination = math.radians(self.lookup(self.declination, lat_deg, lon_deg) * self.declination_scale_deg)
        inclination = math.radians(self.lookup(self.inclination, lat_deg, lon_deg) * self.inclination_scale_deg)
        strength = self.lookup(self.totalintensity, lat_deg, lon_deg) * self.totalintensity_scale_nt * 1e-5  # nT -> G
        horizontal = strength * cos(inclination)
        return horizontal * cos(declination), horizontal * sin(declination), strength * sin(inclination)


@functools.cache
def tables() -> MagneticTables:
    """The tables shipped with the harness (``magnetic_tables.json``)."""
    data = json.loads(TABLES.read_text())
    return MagneticTables(
        model=data["model"],
        **{name: tuple(tuple(row) for row in data[name]) for name in NAMES},
        declination_scale_deg=data["declination_scale_deg"],
        inclination_scale_deg=data["inclination_scale_deg"],
        totalintensity_scale_nt=data["totalintensity_scale_nt"],
    )


def parse_px4_tables(text: str) -> dict:
    """The tables of PX4's ``geo_magnetic_tables.hpp``, as ``magnetic_tables.json`` holds them."""
    out: dict = {}
    model = re.search(r"// Model: (.*?),\s*\n// Version: .*\n// Date: (.*?),", text)
    if model is None:
        raise ValueError("no '// Model:' and '// Date:' lines: not PX4's geo_magnetic_tables.hpp")
    out["model"] = f"{model.group(1)}, {model.group(2)}"
    for name, infix in NAMES.items():
        body = re.search(rf"{name}_table\[19\]\[37\] \{{(.*?)\n\}};", text, re.S)
        scale = re.search(rf"WMM_{infix}_SCALE_TO_\w+ = ([0-9.eE+-]+)f;", text)
        if body is None or scale is None:
            raise ValueError(f"no {name}_table or its scale in the file")
        rows = [
            [int(x) for x in re.findall(r"-?\d+", line.split("*/", 1)[1])]
            for line in body.group(1).splitlines()
            if "/* LAT:" in line
        ]
        if len(rows) != 19 or any(len(r) != 37 for r in rows):
            raise ValueError(f"{name}_table is not 19 x 37")
        out[name] = rows
        unit = "nt" if name == "totalintensity" else "deg"
        out[f"{name}_scale_{unit}"] = float(scale.group(1))
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    data = parse_px4_tables(Path(argv[0]).read_text())
    rows = ",\n".join(f'  "{k}": {json.dumps(v)}' for k, v in data.items())
    TABLES.write_text("{\n" + rows + "\n}\n")
    print(f"{TABLES}: {data['model']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
