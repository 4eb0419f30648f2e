"""``swarm plot FILE``: a recorded flight in the manner of the paper's figures 4-11.

Four panels: the x-y paths (east right, north up; starts as circles, every target the run had
as a star inside its goal radius, every collision as a red cross where it began), each vehicle's
horizontal speed, commanded (dashed) against actual (solid) velocity north and east, and the
minimum separation between airborne vehicles (3-D, as ``harness.run.score`` judges collisions) with
the collision distance. ``flight_data`` extracts the series (tested on their own); the
figure is drawn with matplotlib.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.learning.task import COLLISION_DISTANCE_M
from contracts.units import NS
from harness.recording.reader import RecordedRun, Recording

LEGEND_MAX = 10
"""A swarm of more vehicles than this gets no legend (its colours repeat anyway)."""


@dataclass(frozen=True)
class FlightData:
    """Series of one recorded run; T ticks, N vehicles, batch (time) first."""

    name: str
    t_s: np.ndarray
    """(T,) tick times, s."""
    position_ne: np.ndarray
    """(T, N, 2) m north, east of the scenario's centre."""
    down: np.ndarray
    """(T, N) m down (NED): minus the altitude."""
    velocity_ne: np.ndarray
    """(T, N, 2) m/s."""
    airborne: np.ndarray
    """(T, N) bool."""
    command_ne: np.ndarray
    """(T, N, 2) m/s: the velocity each agent commanded at the tick (NaN before its first state)."""
    targets: list[tuple[float, np.ndarray]]
    """(time in s, (N, 2) targets) every time the targets were set."""
    goal_radius_m: float

    @property
    def speed(self) -> np.ndarray:
        """(T, N) horizontal speed, m/s."""
        return np.hypot(self.velocity_ne[..., 0], self.velocity_ne[..., 1])

    def _distances(self) -> np.ndarray:
        """(T, N, N) 3-D distances between airborne vehicles; inf for a vehicle and itself, or one on the ground."""
        position = np.concatenate([self.position_ne, self.down[..., None]], axis=-1)
        d = np.linalg.norm(position[:, :, None] - position[:, None], axis=-1)
        both = self.airborne[:, :, None] & self.airborne[:, None] & ~np.eye(d.shape[1], dtype=bool)
        return np.where(both, d, np.inf)

    @property
    def min_separation(self) -> np.ndarray:
        """(T,) smallest distance between two airborne vehicles, m (NaN with fewer than two)."""
        out = self._distances().min(axis=(1, 2), initial=np.inf)
        return np.where(np.isfinite(out), out, np.nan)

    @property
    def collisions(self) -> list[tuple[int, int, int]]:
        """(tick, i, j) where vehicles i < j came closer than the collision distance, each time it began."""
        close = self._distances() < COLLISION_DISTANCE_M
        began = close & ~np.concatenate([np.zeros_like(close[:1]), close[:-1]])
        return [(int(k), int(i), int(j)) for k, i, j in zip(*np.nonzero(began)) if i < j]


def flight_data(path: Path) -> FlightData:
    with Recording(path) as rec:
        prefix = rec.run_prefix() + "/"
        scenario = RecordedRun.of(rec).scenario
        n = len(scenario.vehicles)
        truths: dict[int, dict[int, dict]] = {}
        commands: dict[int, dict[int, list[float]]] = {}
        targets = []
        for m in rec.messages():
            relative = m.topic.removeprefix(prefix)
            parts = relative.split("/")
            if len(parts) == 3 and parts[0] == "vehicle" and parts[2] == "truth":
                truths.setdefault(m.log_time_ns, {})[int(parts[1])] = m.json()
            elif len(parts) == 3 and parts[0] == "agent" and parts[2] == "state":
                commands.setdefault(m.log_time_ns, {})[int(parts[1])] = m.json()["command"]
            elif relative == "targets":
                targets.append((m.log_time_ns / NS, np.array(m.json()["targets"], dtype=float)))
    times = sorted(t for t, by in truths.items() if len(by) == n)
    pos3 = np.array([[truths[t][i]["position"] for i in range(n)] for t in times]).reshape(len(times), n, 3)
    vel = np.array([[truths[t][i]["velocity"][:2] for i in range(n)] for t in times]).reshape(len(times), n, 2)
    air = np.array([[not truths[t][i]["on_ground"] for i in range(n)] for t in times], dtype=bool).reshape(-1, n)
    cmd = np.full((len(times), n, 2), np.nan)
    for k, t in enumerate(times):
        for i, c in commands.get(t, {}).items():
            cmd[k, i] = c
    return FlightData(
        scenario.name, np.array(times) / NS, pos3[..., :2], pos3[..., 2], vel, air, cmd, targets, scenario.goal_radius_m
    )


def plot_flight(path: Path, out: Path) -> FlightData:
    """Draw the recording ``path`` into the PNG ``out``; the data drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = flight_data(path)
    fig, ((paths, speed), (velocity, separation)) = plt.subplots(2, 2, figsize=(12, 9))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i in range(f.position_ne.shape[1]):
        c = colours[i % len(colours)]
        paths.plot(f.position_ne[:, i, 1], f.position_ne[:, i, 0], color=c, label=f"UAV {i}")
        paths.plot(*f.position_ne[0, i, ::-1], "o", color=c)
        speed.plot(f.t_s, f.speed[:, i], color=c)
        for axis, style in ((0, "-"), (1, ":")):
            velocity.plot(f.t_s, f.velocity_ne[:, i, axis], style, color=c, lw=1.2)
            velocity.plot(f.t_s, f.command_ne[:, i, axis], "--", color=c, lw=0.8, alpha=0.8)
    for _, targets in f.targets:
        for i, (n, e) in enumerate(targets):
            c = colours[i % len(colours)]
            paths.plot(e, n, "*", color=c, ms=12)
            paths.add_patch(plt.Circle((e, n), f.goal_radius_m, color=c, fill=False, lw=0.6))
    for k, i, j in (hits := f.collisions):
        n, e = (f.position_ne[k, i] + f.position_ne[k, j]) / 2
        paths.plot(e, n, "x", color="r", ms=10, mew=2.5, label="collision" if (k, i, j) == hits[0] else None)
    paths.set(xlabel="east (m)", ylabel="north (m)", title=f"paths (o start, * target, x collision: {len(hits)})")
    paths.set_aspect("equal", adjustable="datalim")
    if f.position_ne.shape[1] <= LEGEND_MAX:
        paths.legend(fontsize="small")
    speed.set(xlabel="time (s)", ylabel="horizontal speed (m/s)", title="speed")
    velocity.set(
        xlabel="time (s)",
        ylabel="velocity (m/s)",
        title="velocity: actual north (solid) and east (dotted), commanded (dashed)",
    )
    separation.plot(f.t_s, f.min_separation, color="k")
    separation.axhline(COLLISION_DISTANCE_M, color="r", ls="--", lw=0.8, label="collision distance")
    separation.set(xlabel="time (s)", ylabel="minimum separation (m)", title="minimum separation, airborne vehicles")
    separation.legend(fontsize="small")
    fig.suptitle(f"{f.name}: {path.name}")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return f
