"""The vehicles of a scenario: listed one by one (emulated, an autopilot at a URL, or firmware the
harness starts), or a fleet generated from a count and start and target layouts."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from agents.scenario.fields import FieldReader
from agents.scenario.model import FIRMWARES, PHYSICS, SIH, Environment, Point, VehicleSpec
from contracts import portable
from contracts.errors import ConfigError
from contracts.mavlink_url import parse_url
from vehicles.autopilot.personas import PERSONAS

VEHICLE_KEYS = {
    "start",
    "target",
    "payload_kg",
    "persona",
    "mavlink",
    "system_id",
    "firmware",
    "firmware_path",
    "physics",
}
LAYOUTS = ("grid", "line", "circle", "random")
RANDOM_MARGIN_M = 5.0
"""A random layout keeps this far inside the environment's edges."""
MIN_SEPARATION_M = 1.0
"""Closest two vehicles may start (or be sent) to each other."""


class FleetReader(FieldReader):
    """The ``[[vehicles]]`` entries or the ``[fleet]`` table."""

    def vehicles(self, data: dict, env: Environment) -> list[VehicleSpec]:
        listed, fleet = data.get("vehicles"), data.get("fleet")
        if (listed is None) == (fleet is None):
            self.fail("vehicles", "give either [[vehicles]] entries or one [fleet] table")
            return []
        specs = self.vehicle_list(listed, env) if listed is not None else self.fleet(fleet, env)
        if not 1 <= len(specs) <= 253:
            self.fail("vehicles", f"need 1..253 vehicles (system ids 1..254), got {len(specs)}")
        self.separated([s.start for s in specs], "start")
        self.separated([s.target for s in specs], "target")
        self.one_autopilot_each(specs)
        return specs

    def one_autopilot_each(self, specs: list[VehicleSpec]) -> None:
        """Vehicles on one link must be told apart by their system ids."""
        by_link: dict[str, list[VehicleSpec]] = {}
        for s in specs:
            if s.mavlink is not None:
                by_link.setdefault(s.mavlink.url, []).append(s)
        for url, group in by_link.items():
            ids = [s.system_id for s in group]
            if len(group) > 1 and (None in ids or len(set(ids)) < len(ids)):
                listed = ", ".join(str(s.index) for s in group)
                self.fail(
                    f"vehicles[{group[-1].index}].system_id",
                    f"vehicles {listed} share the link {url}: give each its own system_id",
                )

    def vehicle_list(self, listed: Any, env: Environment) -> list[VehicleSpec]:
        if not isinstance(listed, list) or not all(isinstance(v, dict) for v in listed):
            self.fail("vehicles", "must be an array of tables ([[vehicles]])")
            return []
        specs = []
        for i, v in enumerate(listed):
            path = f"vehicles[{i}]"
            self.known(v, path, VEHICLE_KEYS)
            spec = VehicleSpec(
                index=i,
                start=self.point(v.get("start"), f"{path}.start", env),
                target=self.point(v.get("target"), f"{path}.target", env),
                payload_kg=self.number(v, path, "payload_kg", 0.0, lo=0.0, hi=20.0),
                persona=self.choice(v, path, "persona", "px4", tuple(PERSONAS)),
            )
            if "firmware" in v or "firmware_path" in v or "physics" in v:
                spec = self.firmware(v, path, spec)
            elif "mavlink" in v or "system_id" in v:
                spec = self.external(v, path, spec)
            specs.append(spec)
        return specs

    def firmware(self, v: dict, path: str, spec: VehicleSpec) -> VehicleSpec:
        """An entry that names firmware for the harness to start on the identified model: no URL
        (the run gives it one), no persona (the firmware is what it is); a payload is the physics'."""
        if "firmware" not in v:
            key = "firmware_path" if "firmware_path" in v else "physics"
            self.fail(f"{path}.{key}", "only with firmware = " + " | ".join(f'"{f}"' for f in FIRMWARES))
            return spec
        for other in ("mavlink", "system_id", "persona"):
            if other in v:
                self.fail(f"{path}.{other}", "not with firmware: the harness starts it and gives it its link")
        binary = None
        if "firmware_path" in v:
            name = self.text(v, path, "firmware_path")
            binary = Path(name) if self.base_dir is None else self.base_dir / name
        kind = self.choice(v, path, "firmware", None, FIRMWARES)
        if kind is None:
            return spec
        physics = self.choice(v, path, "physics", PHYSICS[kind][0], PHYSICS[kind])
        if physics == SIH and "payload_kg" in v:
            self.fail(f"{path}.payload_kg", 'not on physics = "sih": PX4\'s SIH physics carries no payload')
        return dataclasses.replace(spec, firmware=kind, firmware_path=binary, physics=physics)

    def external(self, v: dict, path: str, spec: VehicleSpec) -> VehicleSpec:
        """An entry that names an autopilot: its URL, its system id if given. What only an
        emulator has (a persona, a payload to start with) is refused: the autopilot says what it is."""
        if "mavlink" not in v:
            self.fail(f"{path}.system_id", "only for an external vehicle (mavlink = URL)")
            return spec
        try:
            url = parse_url(v["mavlink"])
        except ConfigError as exc:
            self.fail(f"{path}.mavlink", str(exc))
            url = None
        for emulated in ("persona", "payload_kg"):
            if emulated in v:
                self.fail(
                    f"{path}.{emulated}", "only for an emulated vehicle: an external one is what its autopilot is"
                )
        system_id = self.integer(v, path, "system_id", None, 1, 254) if "system_id" in v else None
        return dataclasses.replace(spec, mavlink=url, system_id=system_id)

    def fleet(self, fleet: Any, env: Environment) -> list[VehicleSpec]:
        if not isinstance(fleet, dict):
            self.fail("fleet", "must be a table")
            return []
        self.known(fleet, "fleet", {"count", "start", "target", "payload_kg", "persona"})
        count = self.integer(fleet, "fleet", "count", None, 1, 253)
        starts = self.layout(fleet.get("start"), "fleet.start", count, env)
        targets = self.layout(fleet.get("target"), "fleet.target", count, env)
        payload = self.number(fleet, "fleet", "payload_kg", 0.0, lo=0.0, hi=20.0)
        persona = self.choice(fleet, "fleet", "persona", "px4", tuple(PERSONAS))
        return [VehicleSpec(i, s, t, payload, persona) for i, (s, t) in enumerate(zip(starts, targets))]

    def layout(self, spec: Any, path: str, count: int, env: Environment) -> list[Point]:
        if not isinstance(spec, dict):
            self.fail(path, 'must be a table: { layout = "grid" | "line" | "circle" | "random", ... }')
            return [(0.0, 0.0)] * count
        self.known(spec, path, {"layout", "center", "spacing_m", "radius_m", "heading_deg", "bearing_deg", "seed"})
        kind = self.choice(spec, path, "layout", None, LAYOUTS)
        if kind == "random" or "seed" in spec:
            return self.random_layout(spec, path, count, env)
        center = self.point(spec.get("center", [0.0, 0.0]), f"{path}.center", env)
        spacing = self.number(spec, path, "spacing_m", 5.0, positive=True)
        radius = self.number(spec, path, "radius_m", 20.0, positive=True)
        heading = math.radians(self.number(spec, path, "heading_deg", 90.0, lo=-360.0, hi=360.0))
        bearing = math.radians(self.number(spec, path, "bearing_deg", 0.0, lo=-360.0, hi=360.0))
        points = formation(kind, count, center, spacing, radius, heading, bearing)
        outside = [p for p in points if not env.contains(p)]
        if outside:
            self.fail(path, f"{len(outside)} of {count} positions fall outside the environment")
        return points

    def random_layout(self, spec: dict, path: str, count: int, env: Environment) -> list[Point]:
        """``{ layout = "random", seed = S, spacing_m = 5 }``: uniform in the environment (less a
        margin), each point ``spacing_m`` from the others, as the training environment draws them."""
        if spec.get("layout") != "random":
            self.fail(f"{path}.seed", 'only for layout = "random"')
        self.known(spec, path, {"layout", "seed", "spacing_m"})
        seed = self.integer(spec, path, "seed", None, 0, 2**63 - 1)
        spacing = self.number(spec, path, "spacing_m", 5.0, lo=MIN_SEPARATION_M, hi=100.0)
        half = (env.size_m[0] / 2 - RANDOM_MARGIN_M, env.size_m[1] / 2 - RANDOM_MARGIN_M)
        if min(half) <= 0 or count * spacing**2 > 0.25 * 4 * half[0] * half[1]:  # sparse: drawn fast
            self.fail(path, f"{count} points {spacing:g} m apart do not fit in the environment")
            return [(0.0, 0.0)] * count
        return random_layout(count, seed, half, spacing)

    def separated(self, points: list[Point], what: str) -> None:
        for i in range(len(points)):
            for j in range(i + 1, len(points)):
                if portable.hypot(points[i][0] - points[j][0], points[i][1] - points[j][1]) < MIN_SEPARATION_M:
                    self.fail(f"vehicles[{j}].{what}", f"within {MIN_SEPARATION_M:g} m of vehicles[{i}].{what}")
                    return


def formation(
    kind: str, count: int, center: Point, spacing: float, radius: float, heading: float, bearing: float = 0.0
) -> list[Point]:
    """Positions of ``count`` vehicles in a layout around ``center``.

    grid: rows of ceil(sqrt(count)); line: along ``heading`` (0 = north, 90 = east); circle: of
    ``radius``, evenly, the first at ``bearing`` (radians, 0 = north) from the centre (a target
    circle at ``bearing`` + 180 degrees sends each vehicle across: a symmetric conflict).
    """
    if kind == "circle":
        angles = [bearing + 2 * portable.PI * i / count for i in range(count)]
        return [(center[0] + radius * portable.cos(a), center[1] + radius * portable.sin(a)) for a in angles]
    if kind == "line":
        offsets = [(i - (count - 1) / 2) * spacing for i in range(count)]
        c, s = portable.cos(heading), portable.sin(heading)
        return [(center[0] + o * c, center[1] + o * s) for o in offsets]
    cols = math.ceil(math.sqrt(count))
    rows = math.ceil(count / cols)
    return [
        (center[0] + (i // cols - (rows - 1) / 2) * spacing, center[1] + (i % cols - (cols - 1) / 2) * spacing)
        for i in range(count)
    ]


def random_layout(count: int, seed: int, half: Point, spacing: float) -> list[Point]:
    """``count`` points uniform in [-half, half] (north, east), each ``spacing`` m or more from
    those before it (drawn again until it is). numpy's generator: the same points on any machine."""
    rng = np.random.default_rng(seed)
    chosen: list[Point] = []
    while len(chosen) < count:
        n, e = (float(x) for x in rng.uniform((-half[0], -half[1]), half))
        if all(portable.hypot(n - p[0], e - p[1]) >= spacing for p in chosen):
            chosen.append((n, e))
    return chosen
