"""Scoring a run from the vehicles' ground truth and the agents' states, tick by tick.

Success is ``agents.learning.task``'s: every vehicle within the goal radius of its (final) target at the
same time, after the last timeline event, and no collision. Times are counted from the mission
start, the first tick at which every agent flies under its policy (take-off is not part of the
task).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agents.companion.neighbours import AIRBORNE_PHASES
from agents.learning.task import COLLISION_DISTANCE_M, failures, succeeded
from contracts import portable
from contracts.units import NS


@dataclass
class _PerVehicle:
    arrival_s: float | None = None
    max_speed: float = 0.0
    min_separation_m: float = math.inf
    path_m: float = 0.0
    smooth_sum: float = 0.0
    smooth_count: int = 0
    final_distance_m: float = math.nan


@dataclass
class Score:
    """Accumulates one run. ``update`` once per tick with the N vehicles' truth and N agent states.

    Args:
        goal_radius_m: success radius.
    """

    goal_radius_m: float
    mission_start_ns: int | None = None
    arrived_ns: int | None = None
    """When every vehicle was first in its goal at once (the run stops there)."""
    collisions: int = 0
    min_separation_m: float = math.inf
    ticks: int = 0
    _vehicles: list[_PerVehicle] = field(default_factory=list)
    _colliding: set[tuple[int, int]] = field(default_factory=set)
    _last_position: np.ndarray | None = None
    _last_command: np.ndarray | None = None
    _counted: np.ndarray | None = None

    def update(
        self,
        t_ns: int,
        position: np.ndarray,
        velocity: np.ndarray,
        airborne: np.ndarray,
        flying: np.ndarray,
        command: np.ndarray,
        target: np.ndarray,
        final_targets: bool,
    ) -> np.ndarray:
        """One tick: ``goal`` then ``motion``. Shapes: position, velocity (N, 3); airborne,
        flying (N,) bool; command, target (N, 2). ``final_targets``: no timeline event is
        pending. Returns the (N,) horizontal distances to target, m."""
        distance = self.goal(t_ns, position, flying, target, final_targets)
        self.motion(position, velocity, airborne, flying, command)
        return distance

    def motion(
        self, position: np.ndarray, velocity: np.ndarray, airborne: np.ndarray, flying: np.ndarray, command: np.ndarray
    ) -> None:
        """Separation, collisions, speeds, paths and smoothness of one tick (after its ``goal``)."""
        self._separation(position, airborne)
        self._motion(position, velocity, command, flying)

    def goal(
        self,
        t_ns: int,
        position: np.ndarray,
        flying: np.ndarray,
        target: np.ndarray,
        final_targets: bool,
        counted: np.ndarray | None = None,
    ) -> np.ndarray:
        """The mission start, arrivals and success of one tick; the (N,) distances to target, m.
        ``counted`` (N,) bool: the members a fault has not struck (all by default); only they
        start the mission and must arrive, and with none left nobody arrives."""
        n = len(position)
        counted = np.ones(n, dtype=bool) if counted is None else counted
        if not self._vehicles:
            self._vehicles = [_PerVehicle() for _ in range(n)]
        self.ticks += 1
        if self.mission_start_ns is None and counted.any() and flying[counted].all():
            self.mission_start_ns = t_ns
        distance = portable.ufunc("hypot")(*(position[:, :2] - target).T)
        in_goal = distance <= self.goal_radius_m
        start = self.mission_start_ns
        for i, v in enumerate(self._vehicles):
            v.final_distance_m = float(distance[i])
            if start is not None and final_targets and in_goal[i] and counted[i] and v.arrival_s is None:
                v.arrival_s = (t_ns - start) / NS
        whole = counted.any() and in_goal[counted].all()
        if start is not None and final_targets and self.arrived_ns is None and whole:
            self.arrived_ns = t_ns
        self._counted = counted
        return distance

    def _separation(self, position: np.ndarray, airborne: np.ndarray) -> None:
        n = len(position)
        if n < 2:
            return
        d = _norm3(position[:, None, :] - position[None, :, :])
        both = airborne[:, None] & airborne[None, :]
        d = np.where(both & ~np.eye(n, dtype=bool), d, np.inf)
        nearest = d.min(axis=1)
        for i, v in enumerate(self._vehicles):
            v.min_separation_m = min(v.min_separation_m, float(nearest[i]))
        self.min_separation_m = min(self.min_separation_m, float(nearest.min()))
        close = {(int(i), int(j)) for i, j in zip(*np.nonzero(d < COLLISION_DISTANCE_M)) if i < j}
        self.collisions += len(close - self._colliding)
        self._colliding = close

    def _motion(self, position: np.ndarray, velocity: np.ndarray, command: np.ndarray, flying: np.ndarray) -> None:
        speed = portable.ufunc("hypot")(velocity[:, 0], velocity[:, 1])
        step = None if self._last_position is None else _norm3(position - self._last_position)
        change = None if self._last_command is None else portable.ufunc("hypot")(*(command - self._last_command).T)
        for i, v in enumerate(self._vehicles):
            v.max_speed = max(v.max_speed, float(speed[i]))
            if step is not None:
                v.path_m += float(step[i])
            if change is not None and flying[i]:
                v.smooth_sum += float(change[i])
                v.smooth_count += 1
        self._last_position, self._last_command = position.copy(), command.copy()

    # ------------------------------------------------------------------ results
    @property
    def arrived(self) -> bool:
        """Every vehicle has been in its goal at the same time."""
        return self.arrived_ns is not None

    @property
    def success(self) -> bool:
        return bool(succeeded(self.arrived, self.collisions))

    def summary(self) -> dict:
        """The run's figures (times in simulated seconds from the mission start)."""
        counted = self._counted if self._counted is not None else np.ones(len(self._vehicles), dtype=bool)
        arrivals = [v.arrival_s for v, c in zip(self._vehicles, counted) if c]
        known = [a for a in arrivals if a is not None]
        smooth_n = sum(v.smooth_count for v in self._vehicles)
        start, arrived = self.mission_start_ns, self.arrived_ns
        elapsed = None if start is None or arrived is None else (arrived - start) / NS
        return {
            "success": self.success,
            "failed": failures(self.arrived, self.collisions),
            "mission_start_s": _s(self.mission_start_ns),
            "time_to_arrival_s": elapsed,
            "time_to_success_s": elapsed if self.success else None,
            "arrival_spread_s": max(known) - min(known) if len(known) == len(arrivals) and known else None,
            "min_separation_m": _finite(self.min_separation_m),
            "collisions": self.collisions,
            "max_speed_mps": max((v.max_speed for v in self._vehicles), default=0.0),
            "smoothness_mps": sum(v.smooth_sum for v in self._vehicles) / smooth_n if smooth_n else None,
            "vehicles": [
                {
                    "id": i,
                    "arrival_s": v.arrival_s,
                    "final_distance_m": v.final_distance_m,
                    "max_speed_mps": v.max_speed,
                    "min_separation_m": _finite(v.min_separation_m),
                    "path_m": v.path_m,
                    "smoothness_mps": v.smooth_sum / v.smooth_count if v.smooth_count else None,
                }
                for i, v in enumerate(self._vehicles)
            ],
        }


def _norm3(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (...) Euclidean lengths, summed x, y, z in that order (no BLAS, no libm)."""
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])


def _s(ns: int | None) -> float | None:
    return None if ns is None else ns / NS


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def reported_truth(state: dict) -> dict:
    """An autopilot's "truth" for scoring: what its agent reports from the vehicle's telemetry
    (the harness has no other view of a real vehicle)."""
    airborne = state["phase"] in AIRBORNE_PHASES or (state["phase"] == "yielded" and state["altitude_m"] > 0.5)
    return {
        "position": [*state["position"], -state["altitude_m"]],
        "velocity": [*state["velocity"], 0.0],
        "on_ground": not airborne,
        "refused_datagrams": 0,
        "refused_frames": 0,
    }
