"""The paper's navigation task as a batched environment over the shared vehicle model.

``SwarmNavigation`` steps E environments of N agents at once (arrays batch first: ``(E, N, ...)``)
on one ``Multirotor`` of batch ``(E, N)``: the same implementation the vehicle processes fly.
Each step is one decision period (0.1 s: 10 internal steps of the model). What an agent observes
is built by ``agents.learning.swarm_observation`` on the row functions the agent process runs, with the same
timing: its own state now, its neighbours' states as they were one step earlier (what the
harness's radio delivers in lockstep), and its action acting from now on.

Reward (the paper's eq. 8 with its constants): each agent gets ``-omega * d_i`` (its distance to
its target), ``+r_goal`` while within the goal radius, ``+r_swarm`` when every agent is, and
``r_collision`` when it is closer than ``collision_m`` to another. An episode ends on the swarm
goal or a collision (terminated) or after ``max_steps`` (truncated). An action that would take
an agent out of the environment is ignored, as in the paper: it hovers for that step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from agents.companion.autopilot_link import climb_velocity
from agents.learning.swarm_observation import swarm_observation, swarm_vectors
from agents.learning.task import COLLISION_DISTANCE_M
from contracts import portable
from contracts.observation import (
    Observation,
)
from vehicles.dynamics.model import Multirotor
from vehicles.dynamics.model_params import VehicleParams
from vehicles.dynamics.plant import Ch, Tilt

FloatArray = np.ndarray
NORTH, EAST = 0, 1
STATE_LAYOUT = (
    "position_n",
    "position_e",
    "velocity_n",
    "velocity_e",
    "target_n",
    "target_e",
    "tilt_n",
    "tilt_e",
    "tilt_rate_n",
    "tilt_rate_e",
    "reference_n",
    "reference_e",
)
"""Per agent in ``SwarmNavigation.state``."""
STATE_FEATURES = len(STATE_LAYOUT)


CROSSING_APPROACH_M = (15.0, 35.0)
"""Crossing episodes: the distance of every start from the meeting point, drawn per episode."""
CROSSING_BEYOND_M = (5.0, 35.0)
"""Crossing episodes: each target's distance beyond the meeting point, drawn per agent."""
CROSSING_ATTEMPTS = 10_000
"""Draws of a crossing episode before giving up (20 agents hardly ever fit around one point)."""
CROSSING_CENTRE = 0.6
"""Crossing episodes meet in this central share of the area (per axis), leaving room for the paths."""
CONFLICT_RADIUS_M = (20.0, 35.0)
"""Conflict episodes: the radius of the circle the agents start on, drawn per episode (at least
what ``min_start_separation_m`` between neighbours on it needs)."""
CONFLICT_JITTER = 0.1
"""Conflict episodes: each agent's bearing on the circle moves by up to this share of the even
spacing, so that the conflict is symmetric but not exactly (exact symmetry is a tie no one breaks)."""
FORMATION_SPACING = (1.0, 1.4)
"""Packed episodes: a formation's spacing, in multiples of ``min_start_separation_m``, drawn per
formation."""


@dataclass(frozen=True)
class EnvConfig:
    """One batch of the task."""

    agents: int = 3
    """N, agents per environment."""
    envs: int = 1
    """E, environments stepped together."""
    size_m: tuple[float, float] = (100.0, 100.0)
    """Extent north and east, centred on 0 (the paper's 100 x 100 m)."""
    max_speed: float = 1.0
    """Actions are velocities of at most this, m/s (the speed of every episode unless
    ``speed_range`` is set)."""
    speed_range: tuple[float, float] | None = None
    """(lo, hi) m/s: each episode draws its maximum speed log-uniformly from this range."""
    dims: Literal[1, 2] = 2
    """2: random targets anywhere; 1: each random target lies due north or south of its start
    (the curriculum's first stages)."""
    credit: Literal["local", "difference", "team"] = "local"
    """``Step.reward``: ``local`` eq. 8 per agent; ``difference`` the difference reward
    G(z) - G(z_-i) of each agent (G the swarm's summed eq. 8 reward, z_-i the swarm without
    agent i); ``team`` G for every agent."""
    goal_radius_m: float = 2.0
    observation_range_m: float = 50.0
    neighbours: int = 2
    """k, neighbours observed."""
    period_s: float = 0.1
    """One action per period (10 internal steps of the model)."""
    altitude_m: float = 10.0
    max_steps: int = 3000
    omega: float = 0.01
    r_goal: float = 10.0
    r_swarm: float = 100.0
    r_collision: float = -100.0
    collision_m: float = COLLISION_DISTANCE_M
    """Closer than this (3-D, centre to centre) is a collision, as the harness scores it."""
    min_start_separation_m: float = 5.0
    """Random starts and targets are at least this far apart."""
    crossing_fraction: float = 0.0
    """Share of random 2-D episodes whose paths cross: every agent starts the same distance
    from one random point and has its target beyond it on the same line, so that at equal
    speeds they all arrive there together (the conflicts that random starts and targets in a
    large area seldom make)."""
    conflict_fraction: float = 0.0
    """Share of random 2-D episodes (after the crossing and packed ones) that are symmetric
    conflicts: the agents evenly around a circle (``CONFLICT_RADIUS_M``), each target on the
    opposite side, so that every straight path meets at the centre at the same time. Unlike
    crossing episodes these fit any N (the circle grows)."""
    packed_fraction: float = 0.0
    """Share of random 2-D episodes (after the crossing ones) whose targets form a tight grid
    (``formation``): 1 to sqrt(N) rows, ``FORMATION_SPACING`` apart, turned at random, and whose
    starts form another in half of them. The paper's line_10 and swarm_50 end in such
    formations; random targets in a large area never do, and an agent must learn to reach its
    goal between neighbours who already stand in theirs."""

    def __post_init__(self) -> None:
        if self.agents < 1 or self.envs < 1 or self.neighbours < 0:
            raise ValueError("agents and envs must be >= 1, neighbours >= 0")
        if not (self.max_speed > 0 and self.goal_radius_m > 0 and self.period_s > 0):
            raise ValueError("max_speed, goal_radius_m and period_s must be > 0")
        if self.speed_range is not None and not 0 < self.speed_range[0] <= self.speed_range[1]:
            raise ValueError("speed_range must be (lo, hi) with 0 < lo <= hi")
        fractions = (self.crossing_fraction, self.packed_fraction, self.conflict_fraction)
        if min(fractions) < 0.0 or sum(fractions) > 1.0:
            raise ValueError("crossing, packed and conflict fractions must be >= 0, together at most 1")


@dataclass(frozen=True)
class Step:
    """What ``SwarmNavigation.step`` returns. Shapes: obs (E, N, D); reward (E, N); the flags (E,)."""

    obs: FloatArray
    reward: FloatArray
    """(E, N) as ``EnvConfig.credit`` says."""
    terminated: FloatArray
    truncated: FloatArray
    in_goal: FloatArray
    """(E, N) bool."""
    collided: FloatArray
    """(E, N) bool."""
    distance: FloatArray
    """(E, N) horizontal distance to target, m."""


class SwarmNavigation:
    """Batched navigation: ``reset`` then ``step`` with (E, N, 2) north/east velocity actions."""

    def __init__(self, config: EnvConfig, seed: int = 0) -> None:
        self.config = config
        self.rng = np.random.default_rng(seed)
        c = config
        self.model = Multirotor(VehicleParams(), batch=(c.envs, c.agents))
        self.steps_per_action = int(round(c.period_s / self.model.params.dt))
        self.target = np.zeros((c.envs, c.agents, 2))
        self.t = np.zeros(c.envs, dtype=np.int64)
        self.max_speed = np.full(c.envs, c.max_speed)
        """(E,) each episode's maximum speed, m/s."""
        self._heard_position = np.zeros((c.envs, c.agents, 2))
        self._heard_velocity = np.zeros((c.envs, c.agents, 2))
        self._reference = np.zeros((c.envs, c.agents, 2))
        self._read_model()

    # ------------------------------------------------------------------ episodes
    def reset(
        self, starts: FloatArray | None = None, targets: FloatArray | None = None, mask: FloatArray | None = None
    ) -> FloatArray:
        """Start episodes (all, or the environments where ``mask`` (E,) is true), hovering at the
        altitude. ``starts``/``targets``: (E, N, 2) north/east, random when None. Returns obs."""
        c = self.config
        m = np.ones(c.envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        shaped = c.crossing_fraction + c.packed_fraction + c.conflict_fraction
        if starts is None and targets is None and shaped > 0 and c.dims == 2:
            starts, targets = self._random_episodes(m)
        starts = self._random_points(m) if starts is None else np.asarray(starts, dtype=float)
        targets = self._random_targets(m, starts) if targets is None else np.asarray(targets, dtype=float)
        if c.speed_range is not None:
            lo, hi = np.log(c.speed_range)
            self.max_speed[m] = np.exp(self.rng.uniform(lo, hi, int(m.sum())))
        pos = np.zeros((c.envs, c.agents, 3))
        pos[..., :2] = starts
        pos[..., 2] = -c.altitude_m
        self.model.reset(mask=np.broadcast_to(m[:, None], (c.envs, c.agents)), position_ned=pos, airborne=True)
        self._read_model()
        self.target[m] = targets[m]
        self.t[m] = 0
        self._reference[m] = 0.0
        self._remember_heard(m)
        return self.observations()

    def _random_points(self, mask: FloatArray, east: FloatArray | None = None) -> FloatArray:
        """(E, N, 2) points inside the environment, ``min_start_separation_m`` apart; with
        ``east`` (E, N), each point keeps that east coordinate."""
        c = self.config
        half = np.array(c.size_m) / 2 - min(c.goal_radius_m, c.min_start_separation_m)
        out = np.zeros((c.envs, c.agents, 2))
        for e in np.flatnonzero(mask):
            chosen: list[FloatArray] = []
            while len(chosen) < c.agents:
                p = self.rng.uniform(-half, half)
                if east is not None:
                    p[EAST] = east[e, len(chosen)]
                if all(np.hypot(*(p - q)) >= c.min_start_separation_m for q in chosen):
                    chosen.append(p)
            out[e] = chosen
        return out

    def _random_targets(self, mask: FloatArray, starts: FloatArray) -> FloatArray:
        return self._random_points(mask, starts[..., EAST] if self.config.dims == 1 else None)

    def _random_episodes(self, mask: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(E, N, 2) starts and targets: crossing ones in ``crossing_fraction`` of the masked
        environments, packed ones in ``packed_fraction``, conflicts in ``conflict_fraction``,
        independent random points in the others."""
        c = self.config
        kind = self.rng.random(c.envs)
        crossing = mask & (kind < c.crossing_fraction)
        packed = mask & ~crossing & (kind < c.crossing_fraction + c.packed_fraction)
        conflict = mask & ~crossing & ~packed & (kind < c.crossing_fraction + c.packed_fraction + c.conflict_fraction)
        starts = self._random_points(mask & ~crossing & ~conflict)
        targets = self._random_targets(mask & ~crossing & ~packed & ~conflict, starts)
        for e in np.flatnonzero(crossing):
            starts[e], targets[e] = self._crossing_paths()
        for e in np.flatnonzero(conflict):
            starts[e], targets[e] = self._conflict_paths()
        for e in np.flatnonzero(packed):
            targets[e] = self._formation()
            if self.rng.random() < 0.5:
                starts[e] = self._formation()
        return starts, targets

    def _formation(self) -> FloatArray:
        """(N, 2) the points of a grid inside the area, in random order: 1 to ceil(sqrt(N)) rows,
        ``FORMATION_SPACING`` times ``min_start_separation_m`` apart, turned by a random angle."""
        c = self.config
        rows = int(self.rng.integers(1, math.ceil(math.sqrt(c.agents)) + 1))
        cols = math.ceil(c.agents / rows)
        spacing = c.min_start_separation_m * self.rng.uniform(*FORMATION_SPACING)
        grid = np.stack(np.meshgrid(np.arange(cols) - (cols - 1) / 2, np.arange(rows) - (rows - 1) / 2), -1)
        points = grid.reshape(-1, 2)[self.rng.permutation(rows * cols)[: c.agents]] * spacing
        turn = self.rng.uniform(0.0, 2.0 * np.pi)
        points = points @ np.array([[np.cos(turn), np.sin(turn)], [-np.sin(turn), np.cos(turn)]])
        room = np.maximum(np.array(c.size_m) / 2 - c.goal_radius_m - np.abs(points).max(axis=0), 0.0)
        return points + self.rng.uniform(-room, room)

    def _crossing_paths(self) -> tuple[FloatArray, FloatArray]:
        """(N, 2) starts and targets of one episode whose straight paths meet at one point, the
        starts all ``CROSSING_APPROACH_M`` from it; drawn again until every start and target lies
        inside the area and they are ``min_start_separation_m`` apart; ``ValueError`` when no draw
        of ``CROSSING_ATTEMPTS`` does (too many agents for one meeting point)."""
        c = self.config
        half = np.array(c.size_m) / 2 - min(c.goal_radius_m, c.min_start_separation_m)
        for _ in range(CROSSING_ATTEMPTS):
            meet = self.rng.uniform(-half, half) * CROSSING_CENTRE
            heading = self.rng.uniform(0.0, 2.0 * np.pi, c.agents)
            way = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
            approach = self.rng.uniform(*CROSSING_APPROACH_M)
            beyond = self.rng.uniform(*CROSSING_BEYOND_M, (c.agents, 1))
            starts, targets = meet - approach * way, meet + beyond * way
            if all(np.all(np.abs(p) <= half) and _separated(p, c.min_start_separation_m) for p in (starts, targets)):
                return starts, targets
        raise ValueError(
            f"no crossing episode of {c.agents} agents {c.min_start_separation_m:g} m apart in {CROSSING_ATTEMPTS} "
            "draws: fewer agents, or crossing_fraction = 0"
        )

    def _conflict_paths(self) -> tuple[FloatArray, FloatArray]:
        """(N, 2) starts and targets of a symmetric conflict: N bearings evenly around a circle
        (turned at random, each moved by up to ``CONFLICT_JITTER`` of the spacing), the starts
        on it and each target opposite its start, the circle's centre anywhere it fits. Its
        radius is drawn from ``CONFLICT_RADIUS_M``, and is at least what puts neighbouring
        starts ``min_start_separation_m`` apart. ``ValueError`` where the area cannot hold it."""
        c = self.config
        n = c.agents
        spacing = 2.0 * np.pi / n
        bearing = self.rng.uniform(0.0, 2.0 * np.pi) + spacing * (
            np.arange(n) + self.rng.uniform(-CONFLICT_JITTER, CONFLICT_JITTER, n)
        )
        closest = spacing * (1.0 - 2.0 * CONFLICT_JITTER)  # the smallest angle between neighbours
        needed = c.min_start_separation_m / (2.0 * np.sin(closest / 2)) if n > 1 else 0.0
        radius = max(self.rng.uniform(*CONFLICT_RADIUS_M), needed)
        room = np.array(c.size_m) / 2 - c.goal_radius_m - radius
        if np.any(room < 0):
            raise ValueError(f"a conflict of {n} agents needs a circle of {radius:.1f} m: {c.size_m} m is too small")
        centre = self.rng.uniform(-room, room)
        way = np.stack([np.cos(bearing), np.sin(bearing)], axis=-1)
        return centre + radius * way, centre - radius * way

    # ------------------------------------------------------------------ stepping
    def step(self, action: FloatArray) -> Step:
        """Apply (E, N, 2) north/east velocities (m/s, limited to ``max_speed``) for one period."""
        c = self.config
        self._remember_heard()
        v = self._admissible(np.asarray(action, dtype=float))
        self._reference = v
        ref = np.zeros((c.envs, c.agents, 3))
        ref[..., :2] = v
        ref[..., 2] = climb_velocity(self._position[..., 2], c.altitude_m)
        self.model.step(ref, np.zeros((c.envs, c.agents)), steps=self.steps_per_action)
        self._read_model()
        self.t += 1
        return self._outcome()

    def _read_model(self) -> None:
        """Read the vehicles' positions and velocities (E, N, 3) once per step."""
        self._position, self._velocity = self.model.motion()

    def _admissible(self, action: FloatArray) -> FloatArray:
        """Limit the speed; zero the actions that would leave the environment (the paper ignores them)."""
        c = self.config
        out = np.empty((c.envs, c.agents, 2))
        _admissible_actions(
            np.ascontiguousarray(action, dtype=np.float64),
            self.max_speed,
            self._position,
            c.size_m[NORTH] / 2,
            c.size_m[EAST] / 2,
            c.period_s,
            out,
        )
        return out

    def _outcome(self) -> Step:
        c = self.config
        e, n = c.envs, c.agents
        distance, reward = np.empty((e, n)), np.empty((e, n))
        in_goal, collided = np.empty((e, n), dtype=bool), np.empty((e, n), dtype=bool)
        close, swarm = np.zeros((e, n, n), dtype=bool), np.empty(e, dtype=bool)
        _score(
            self._position,
            self.target,
            c.goal_radius_m,
            c.collision_m,
            (c.omega, c.r_goal, c.r_swarm, c.r_collision),
            distance,
            in_goal,
            close,
            collided,
            swarm,
            reward,
        )
        if c.credit == "difference":
            reward = reward + self._others_gain(in_goal, close)
        elif c.credit == "team":
            reward = np.repeat(reward.sum(axis=1, keepdims=True), c.agents, axis=1)
        terminated = swarm | collided.any(axis=1)
        truncated = ~terminated & (self.t >= c.max_steps)
        return Step(self.observations(), reward, terminated, truncated, in_goal, collided, distance)

    def _others_gain(self, in_goal: FloatArray, close: FloatArray) -> FloatArray:
        """(E, N): G(z) - G(z_-i) - r_i, what agent i's presence changes in the others' rewards:
        their swarm bonus (all in goal with i against without i) and the collisions with i."""
        c = self.config
        n = c.agents
        others = ~np.eye(n, dtype=bool)  # others[i, j]: j is not i
        all_others_in = np.all(in_goal[:, None, :] | ~others[None], axis=2)  # (E, N_i)
        swarm_now = in_goal.all(axis=1, keepdims=True)
        bonus = c.r_swarm * (n - 1) * (swarm_now.astype(float) - all_others_in)
        # j collides in z_-i when it is close to some k other than i.
        close_without = np.any(close[:, None, :, :] & others[None, :, None, :], axis=3)  # (E, N_i, N_j)
        lost = (np.asarray(close.any(axis=2))[:, None, :] & ~close_without & others[None]).sum(axis=2)
        return bonus + c.r_collision * lost

    def distance(self) -> FloatArray:
        """(E, N) horizontal distance to target, m."""
        return np.hypot(*(self._position[..., :2] - self.target).transpose(2, 0, 1))

    def _remember_heard(self, mask: FloatArray | None = None) -> None:
        """The neighbours' states an agent will hear next step: this step's, as in lockstep
        (in the environments where ``mask`` (E,) is true; all when None)."""
        m = slice(None) if mask is None else mask
        self._heard_position[m] = self._position[m, :, :2]
        self._heard_velocity[m] = self._velocity[m, :, :2]

    # ------------------------------------------------------------------ what the agents see
    def observation(self, slots: int | None = None) -> Observation:
        """Every agent's ``Observation``, flattened to a batch of E * N rows, with ``slots``
        neighbour slots (None: the config's k). Nearest first, so the first k of a wider view
        (an actor's shield's) are the k-neighbour observation."""
        c = self.config
        return swarm_observation(
            self._position[..., :2],
            self._velocity[..., :2],
            self.target,
            self._heard_position,
            self._heard_velocity,
            c.neighbours if slots is None else slots,
            c.observation_range_m,
        )

    def observations(self, paced: bool = False) -> FloatArray:
        """(E, N, D) normalized observation vectors: ``observation_vector(self.observation(),
        ..., paced)``, computed in one compiled pass by the same row functions."""
        c = self.config
        return swarm_vectors(
            self._position,
            self._velocity,
            self.target,
            self._heard_position,
            self._heard_velocity,
            self.max_speed,
            c.neighbours,
            c.observation_range_m,
            paced,
        )

    def state(self) -> FloatArray:
        """(E, N * STATE_FEATURES) the critic's global state, per agent: position, velocity,
        target, tilt angle and rate, and the velocity reference it flies (its last action),
        north/east each, normalized (positions by the environment's half extent, velocities by
        the maximum speed, tilts by the tilt limit). The tilt and the reference carry what an
        action changes within one step: the velocity itself lags it by several steps."""
        c = self.config
        half = np.array(c.size_m) / 2
        vmax = self.max_speed[:, None, None]
        tilt, lim = self.model.plant.state[..., :, Ch.TILT], self.model.params.limits.max_tilt
        parts = (
            self._position[..., :2] / half,
            self._velocity[..., :2] / vmax,
            self.target / half,
            tilt[..., Tilt.ANGLE, :] / lim,
            tilt[..., Tilt.RATE, :] / lim,
            self._reference / vmax,
        )
        return np.concatenate(parts, axis=-1).reshape(c.envs, -1)


@numba.njit(cache=True)
def _admissible_actions(
    action: FloatArray,
    max_speed: FloatArray,
    position: FloatArray,
    half_n: float,
    half_e: float,
    period_s: float,
    out: FloatArray,
) -> None:
    """``out`` (E, N, 2): each action (E, N, 2) scaled down to its episode's ``max_speed`` (E,),
    or 0 where it would take the agent (``position`` (E, N, 3)) out of the area in one period."""
    for e in range(action.shape[0]):
        for i in range(action.shape[1]):
            speed = portable.jit_hypot(action[e, i, 0], action[e, i, 1])
            scale = max_speed[e] / (speed if speed > 1e-12 else 1e-12)
            if scale > 1.0:
                scale = 1.0
            north, east = action[e, i, 0] * scale, action[e, i, 1] * scale
            inside = (
                abs(position[e, i, 0] + north * period_s) <= half_n
                and abs(position[e, i, 1] + east * period_s) <= half_e
            )
            out[e, i, 0], out[e, i, 1] = (north, east) if inside else (0.0, 0.0)


@numba.njit(cache=True)
def _score(
    position: FloatArray,
    target: FloatArray,
    goal_radius_m: float,
    collision_m: float,
    weights: tuple[float, float, float, float],
    distance: FloatArray,
    in_goal: FloatArray,
    close: FloatArray,
    collided: FloatArray,
    swarm: FloatArray,
    reward: FloatArray,
) -> None:
    """Eq. 8 per agent: from ``position`` (E, N, 3) and ``target`` (E, N, 2) fill ``distance``,
    ``in_goal``, ``collided`` (E, N), ``close`` (E, N, N: pairs closer than ``collision_m`` in
    3-D; it starts all False), ``swarm`` (E,) and ``reward`` (E, N); ``weights`` are omega,
    r_goal, r_swarm and r_collision."""
    omega, r_goal, r_swarm, r_collision = weights
    envs, n = position.shape[0], position.shape[1]
    for e in range(envs):
        swarm[e] = True
        for i in range(n):
            distance[e, i] = portable.jit_hypot(
                position[e, i, 0] - target[e, i, 0], position[e, i, 1] - target[e, i, 1]
            )
            in_goal[e, i] = distance[e, i] <= goal_radius_m
            swarm[e] = swarm[e] and in_goal[e, i]
            for j in range(i + 1, n):
                dx = position[e, i, 0] - position[e, j, 0]
                dy = position[e, i, 1] - position[e, j, 1]
                dz = position[e, i, 2] - position[e, j, 2]
                if math.sqrt(dx * dx + dy * dy + dz * dz) < collision_m:
                    close[e, i, j] = close[e, j, i] = True
        for i in range(n):
            collided[e, i] = False
            for j in range(n):
                collided[e, i] = collided[e, i] or close[e, i, j]
            r = -omega * distance[e, i]
            r += r_goal * (1.0 if in_goal[e, i] else 0.0)
            r += r_swarm * (1.0 if swarm[e] else 0.0)
            r += r_collision * (1.0 if collided[e, i] else 0.0)
            reward[e, i] = r


def _separated(points: FloatArray, distance_m: float) -> bool:
    """Whether the (N, 2) points are pairwise at least ``distance_m`` apart."""
    gap = np.hypot(*(points[:, None] - points[None]).transpose(2, 0, 1))
    return bool(np.all(gap[np.triu_indices(len(points), 1)] >= distance_m))
