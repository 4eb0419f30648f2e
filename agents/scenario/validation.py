"""Scenario files: TOML, validated completely before anything starts.

Every problem in a file is collected and reported at once, each naming the file, the field, the
line where it can be found and the reason (``ScenarioError``).
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from agents import policies
from agents.scenario.fleets import FleetReader
from agents.scenario.model import (
    CLOCKS,
    ON_END,
    PX4_SITL,
    AgentSpec,
    Environment,
    Problem,
    Safety,
    Scenario,
    ScenarioError,
    TimelineEvent,
    VehicleSpec,
)
from agents.scenario.timeline import TimelineReader
from contracts.errors import ConfigError
from contracts.geo import Home
from vehicles.mavlink import signing


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; ``ScenarioError`` lists every problem."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ScenarioError(str(p), [Problem("(file)", f"cannot read: {exc.strerror}")]) from None
    return parse_scenario(text, str(p), base_dir=p.parent)


def parse_scenario(text: str, source: str = "<string>", base_dir: Path | None = None) -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"line (\d+)", str(exc))
        raise ScenarioError(source, [Problem("(syntax)", str(exc), int(match.group(1)) if match else None)]) from None
    checker = ScenarioReader(text, base_dir)
    scenario = checker.scenario(data, source)
    if checker.problems:
        raise ScenarioError(source, checker.problems)
    assert scenario is not None
    return scenario


class ScenarioReader(FleetReader, TimelineReader):
    """A whole file: its top-level fields and sections."""

    def scenario(self, data: dict, source: str) -> Scenario | None:
        self.known(
            data,
            "",
            {
                "name",
                "description",
                "seed",
                "duration_s",
                "clock",
                "environment",
                "vehicles",
                "fleet",
                "agents",
                "timeline",
                "success",
                "safety",
            },
        )
        env = self.environment(self.table(data, "environment"))
        vehicles = self.vehicles(data, env)
        agents = self.agents(self.table(data, "agents"))
        success = self.table(data, "success", required=False)
        self.known(success, "success", {"goal_radius_m"})
        goal = self.number(success, "success", "goal_radius_m", 2.0, positive=True)
        timeline = self.timeline(data.get("timeline", []), env, len(vehicles))
        self.on_sih(vehicles, env, timeline)
        scenario = Scenario(
            name=self.text(data, "", "name"),
            description=self.text(data, "", "description", ""),
            seed=self.integer(data, "", "seed", 0, 0, 2**32 - 1),
            duration_s=self.number(data, "", "duration_s", positive=True),
            clock=self.clock(data, vehicles),
            environment=env,
            vehicles=tuple(vehicles),
            agents=agents,
            timeline=tuple(timeline),
            goal_radius_m=goal,
            safety=self.safety(self.table(data, "safety", required=False), env, agents),
            source=source,
        )
        return scenario

    def safety(self, t: dict, env: Environment, agents: AgentSpec) -> Safety:
        """Defaults that never bind in a flight the scenario describes: the ceiling 10 m over the
        flight height, the speed limit 1.5 x max_speed (an actor commands each axis up to
        max_speed, so up to 1.41 x in a diagonal)."""
        self.known(t, "safety", {"fence_margin_m", "max_altitude_m", "max_speed_mps", "start_tolerance_m"})
        ceiling = self.number(t, "safety", "max_altitude_m", env.altitude_m + 10.0, positive=True)
        if ceiling < env.altitude_m:
            self.fail("safety.max_altitude_m", f"{ceiling:g} m is below the flight height of {env.altitude_m:g} m")
        speed = self.number(t, "safety", "max_speed_mps", 1.5 * agents.max_speed, positive=True)
        return Safety(
            fence_margin_m=self.number(t, "safety", "fence_margin_m", 10.0, lo=0.0, hi=1e4),
            max_altitude_m=ceiling,
            max_speed_mps=speed,
            start_tolerance_m=self.number(t, "safety", "start_tolerance_m", 5.0, positive=True),
        )

    def environment(self, t: dict) -> Environment:
        self.known(
            t,
            "environment",
            {"size_m", "origin", "altitude_m", "wind_mps", "gust_std_mps", "position_noise_m", "velocity_noise_mps"},
        )
        size = t.get("size_m")
        if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int | float) and v > 0 for v in size)):
            self.fail("environment.size_m", f"must be [north, east] extents > 0 in metres, got {size!r}")
            size = [1e9, 1e9]
        origin = t.get("origin", [Home().lat_deg, Home().lon_deg, Home().alt_m])
        try:
            home = Home(*(float(v) for v in origin))
        except (TypeError, ValueError):
            self.fail("environment.origin", f"must be [lat_deg, lon_deg, alt_m], got {origin!r}")
            home = Home()
        altitude = self.number(t, "environment", "altitude_m", 10.0, lo=1.0, hi=500.0)
        wind = t.get("wind_mps", [0.0, 0.0, 0.0])
        if not (isinstance(wind, list) and len(wind) == 3 and all(isinstance(v, int | float) for v in wind)):
            self.fail("environment.wind_mps", f"must be [north, east, down] in m/s, got {wind!r}")
            wind = [0.0, 0.0, 0.0]
        noise = {
            key: self.number(t, "environment", key, 0.0, lo=0.0, hi=20.0)
            for key in ("gust_std_mps", "position_noise_m", "velocity_noise_mps")
        }
        return Environment(
            size_m=(float(size[0]), float(size[1])),
            origin=home,
            altitude_m=altitude,
            wind_ned=(float(wind[0]), float(wind[1]), float(wind[2])),
            **noise,
        )

    def clock(self, data: dict, vehicles: list[VehicleSpec]) -> str:
        """Lockstep by default; the wall clock by default when any vehicle is an autopilot, and
        only it for an autopilot at a URL (firmware the harness starts is clocked by its physics)."""
        external = next((v.index for v in vehicles if v.mavlink is not None), None)
        firmware = next((v.index for v in vehicles if v.firmware is not None), None)
        default = "lockstep" if external is None and firmware is None else "realtime"
        clock = self.choice(data, "", "clock", default, CLOCKS)
        if external is not None and clock == "lockstep":
            self.fail(
                "clock",
                f"lockstep needs every vehicle emulated or firmware the harness starts, and vehicles[{external}] "
                'is an autopilot at a URL (mavlink = ...): use clock = "realtime"',
            )
        sih = next((v.index for v in vehicles if v.on_sih), None)
        if clock == "lockstep" and sih is not None:
            self.fail(
                "clock",
                f"vehicles[{sih}] is px4-sitl on PX4's SIH physics, which paces itself on the wall clock: "
                'use clock = "realtime", or physics = "model"',
            )
        return clock

    def on_sih(self, vehicles: list[VehicleSpec], env: Environment, timeline: list[TimelineEvent]) -> None:
        """PX4 SITL on its own SIH physics has no wind, none of the environment's sensor noise, no
        payload to drop; PX4 on the model has no gripper the run drives. A scenario that asks for
        them of such a vehicle is refused."""
        sih = [v.index for v in vehicles if v.on_sih]
        windy = any(env.wind_ned) or env.gust_std_mps or env.position_noise_m or env.velocity_noise_mps
        if sih and windy:
            self.fail(
                "environment",
                f"vehicles[{sih[0]}] is px4-sitl on SIH: its physics has no wind and no sensor noise of ours",
            )
        px4 = {v.index for v in vehicles if v.firmware == PX4_SITL}
        for k, e in enumerate(timeline):
            if e.action == "drop_payload" and (struck := px4 & set(e.vehicles)):
                self.fail(
                    f"timeline[{k}].vehicles",
                    f"vehicles[{min(struck)}] is px4-sitl: the run drives no gripper of PX4's",
                )

    def agents(self, t: dict) -> AgentSpec:
        self.known(
            t,
            "agents",
            {"policy", "max_speed", "observation_range_m", "neighbours", "decision_hz", "on_end", "signing_key"},
        )
        policy = self.text(t, "agents", "policy", policies.DEFAULT)
        if policy.startswith(policies.PREFIX):
            if policies.path(policy) is None:
                self.fail(
                    "agents.policy",
                    f"no bundled policy {policy!r}; bundled: "
                    + (", ".join(f"bundled:{b}" for b in policies.names()) or "none"),
                )
        elif policy.startswith(policies.BUILTIN_PREFIX):
            if policy not in policies.BUILTINS:
                self.fail("agents.policy", f"unknown built-in {policy!r}; built-ins: " + ", ".join(policies.BUILTINS))
        else:
            resolved = Path(policy) if self.base_dir is None else self.base_dir / policy
            if not resolved.is_file():
                self.fail("agents.policy", f"policy file {str(resolved)!r} does not exist")
            policy = str(resolved)
        return AgentSpec(
            policy=policy,
            max_speed=self.number(t, "agents", "max_speed", None, lo=0.1, hi=30.0),
            observation_range_m=self.number(t, "agents", "observation_range_m", 50.0, positive=True),
            neighbours=self.integer(t, "agents", "neighbours", 2, 0, 16),
            decision_hz=self.number(t, "agents", "decision_hz", 10.0, lo=0.5, hi=100.0),
            on_end=self.choice(t, "agents", "on_end", "land", ON_END),
            signing_key=self.signing_key(t),
        )

    def signing_key(self, t: dict) -> Path | None:
        if "signing_key" not in t:
            return None
        name = self.text(t, "agents", "signing_key")
        path = Path(name) if self.base_dir is None else self.base_dir / name
        try:
            signing.load_key(path)
        except ConfigError as exc:
            self.fail("agents.signing_key", str(exc))
        return path.resolve()
