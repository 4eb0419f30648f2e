"""The classic baselines, as policies of the agents' protocol (``agents.policies.policy.Policy``).

Every ``swarm eval`` table shows them beside the learned policy, and the agents fly them in
``swarm run`` too (``policy = "builtin:orca"`` or ``"builtin:straight"``):

- ``StraightPolicy``: straight at the target at full speed, slowing only to stop inside the
  goal. It avoids no one: the lower bound.
- ``OrcaPolicy``: optimal reciprocal collision avoidance (van den Berg et al., 2011) through
  RVO2, the reference implementation (the ``pyrvo`` bindings). It sees what a learned agent sees:
  its own velocity, its k nearest neighbours within the observation range (their offsets and
  velocities, as heard) and its target. It wants to fly straight at the target, as
  ``StraightPolicy`` does, and ORCA changes that velocity as little as it can so that no
  neighbour is hit within ``time_horizon_s``, each side taking half of the avoidance.
- ``PacedOrcaPolicy``: ORCA made for this swarm's task and vehicles. It wants pace's velocity
  (``paced_velocity``: arrive when the slowest neighbour heard does) instead of full speed, and
  its radius grows with the speed by the distance a vehicle lags behind its velocity reference.

Both depend only on what one agent observes, so a decision in ``swarm run`` (a batch of one) is
the same as in the batched evaluation. RVO2 computes in single precision with IEEE operations only
(square roots, no transcendental functions), and the ``pyrvo`` wheel uses baseline x86-64
instructions (no FMA): the same bits on any x86-64 CPU. ``tests/test_baselines.py`` checks it
against a plain-Python ORCA.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from contracts import portable
from contracts.errors import ConfigError
from contracts.observation import Observation

ARRIVE_GAIN = 0.5
"""1/s: near its target a baseline flies at this times the distance to go (it slows within 2 s of
the target at full speed), so that it settles inside the goal radius."""


def preferred_velocity(obs: Observation, max_speed: float | np.ndarray) -> np.ndarray:
    """(B, 2) m/s: straight at the target at ``min(max_speed, ARRIVE_GAIN * distance)``."""
    d = obs.remaining
    speed = np.minimum(max_speed, ARRIVE_GAIN * d)
    return obs.to_target * (speed / np.maximum(d, 1e-9))[:, None]


def paced_velocity(obs: Observation, max_speed: float | np.ndarray, arrive_gain: float = ARRIVE_GAIN) -> np.ndarray:
    """(B, 2) m/s: straight at the target, paced to arrive when the slowest neighbour heard does.

    With d the own distance to go and D the largest of d and the neighbours' remaining distances,
    the speed is ``max_speed * d / D`` (everyone heard arrives together at ``D / max_speed``), and
    at most ``arrive_gain * d`` close to the target. ``max_speed``: a number or (B,)."""
    d = obs.remaining
    slowest = np.max(np.where(obs.neighbour_present, obs.neighbour_remaining, 0.0), axis=1, initial=0.0)
    horizon = np.maximum(np.maximum(d, slowest), 1e-9)
    speed = np.minimum(max_speed * d / horizon, arrive_gain * d)
    direction = obs.to_target / np.maximum(d, 1e-9)[:, None]
    return direction * speed[:, None]


SHIELD_NEIGHBOURS = 8
"""The most neighbours ``OrcaShield`` considers by default: every one an agent hears (the radio's
bounded table, ``agents.companion.neighbours.HEARD``; RVO2's own default is 10). Its cost grows
with them: ``bench/bench_shield.py``."""


@dataclass(frozen=True)
class StraightPolicy:
    """Straight-line flight at the maximum speed: the lower bound, avoiding no one."""

    max_speed: float | np.ndarray
    """m/s; a number or (B,) one per row."""

    def act(self, obs: Observation) -> np.ndarray:
        return preferred_velocity(obs, self.max_speed)


@dataclass(frozen=True)
class OrcaPolicy:
    """ORCA (RVO2) on what each agent observes: its preferred velocity (``preferred_velocity``)
    made collision-free against its observed neighbours for ``time_horizon_s`` (``orca_velocity``).
    """

    max_speed: float | np.ndarray
    """m/s; a number or (B,) one per row."""
    radius_m: float = 1.5
    """Each agent's radius for ORCA: two of them keep 3 m between centres, three times the 1 m
    collision distance, a margin for the vehicles' lag behind their velocity references."""
    time_horizon_s: float = 5.0
    """ORCA's horizon: velocities are kept collision-free for this long."""
    period_s: float = 0.1
    """The decision period (RVO2's time step: how fast an overlap is resolved)."""

    def act(self, obs: Observation) -> np.ndarray:
        vmax = _speeds(self.max_speed, len(obs.velocity))
        radius = np.full(len(vmax), self.radius_m)
        return orca_rows(obs, preferred_velocity(obs, vmax), vmax, radius, self.time_horizon_s, self.period_s)

    def velocity(
        self,
        velocity: np.ndarray,
        preferred: np.ndarray,
        offsets: np.ndarray,
        velocities: np.ndarray,
        max_speed: float,
    ) -> tuple[float, float]:
        """One agent's ORCA velocity with this policy's radius and horizon (``orca_velocity``)."""
        return orca_velocity(
            velocity, preferred, offsets, velocities, max_speed, self.radius_m, self.time_horizon_s, self.period_s
        )


@dataclass(frozen=True)
class OrcaShield:
    """ORCA as a safety filter: any wanted velocities made collision-free against the observed
    neighbours (``orca_rows``), with a radius that grows with the speed.

    A vehicle lags behind its velocity reference, and ORCA's plain 1.5 m radius does not allow
    for it: ORCA collides in 18 % of the random N=10 episodes at 12 m/s. Each agent's radius here
    is ``radius_m + lag_s * v / 2``, v the speed of the fastest of it and its observed
    neighbours, so that a pair keeps the distance both lag by. It grows with the speed flown, not
    the maximum: slow agents still fit between neighbours that stand in their goals 5 m apart.
    ``PacedOrcaPolicy`` filters pace's velocity with it; an exported actor may name one in its
    spec (``shield``), and then flies behind it.

    It considers the first ``neighbours`` slots of the observation it is given, nearest first:
    an actor behind it is observed with that many (``ActorPolicy.view``), however few its
    network reads, so that the shield avoids every neighbour the agent hears. A baseline is
    observed with the agents' k and so considers those.
    """

    radius_m: float = 1.5
    """The radius at standstill, as ``OrcaPolicy``'s."""
    lag_s: float = 0.3
    """s: how far (in time at the speed flown) a vehicle may be off its velocity reference. Paced
    ORCA on the test split at 12 m/s: random N=3, 6 and 10 100 % without a collision (40
    episodes each; ORCA's radius alone: N=10 82 %); random N=50 85 % (20 episodes), where 0.45 s
    and 0.6 s did no better within the noise (95 % and 85 %) and 0.45 s collided once in swarm_50."""
    time_horizon_s: float = 3.0
    """ORCA's horizon, shorter than ``OrcaPolicy``'s 5 s: the larger radius keeps its margin."""
    period_s: float = 0.1
    """The decision period (RVO2's time step)."""
    neighbours: int = SHIELD_NEIGHBOURS
    """The most neighbours it considers, nearest first (``SHIELD_NEIGHBOURS``: all an agent hears)."""

    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "radius_m": (0.1, 50.0),
        "lag_s": (0.0, 10.0),
        "time_horizon_s": (0.1, 60.0),
        "period_s": (0.01, 10.0),
    }
    """The number fields of its spec and their ranges (``neighbours``, an integer, has ``NEIGHBOUR_LIMITS``)."""
    NEIGHBOUR_LIMITS: ClassVar[tuple[int, int]] = (0, 64)

    def filter(self, obs: Observation, wanted: np.ndarray, max_speed: float | np.ndarray) -> np.ndarray:
        """(B, 2) m/s: ``wanted`` (B, 2) made collision-free against the first ``neighbours``
        slots of ``obs`` (all of them where it has fewer), each row within its maximum speed."""
        seen = obs.nearest(min(self.neighbours, obs.slots))
        vmax = _speeds(max_speed, len(wanted))
        radius = self.radius_m + self.lag_s * _fastest(seen) / 2
        return orca_rows(seen, wanted, vmax, radius, self.time_horizon_s, self.period_s)

    def as_spec(self) -> dict[str, float | int | str]:
        return {"method": "orca", **{name: getattr(self, name) for name in self.LIMITS}, "neighbours": self.neighbours}

    @classmethod
    def from_spec(cls, spec: object, neighbours: int | None = None) -> OrcaShield:
        """The shield an actor file's spec names; ``ConfigError`` for anything else.

        ``neighbours``: what a spec without that field considers (a version-3 actor file's shield
        considered the neighbours its network observes); None: the field is required."""
        if not isinstance(spec, dict) or spec.get("method") != "orca":
            raise ConfigError(f"unknown shield {spec!r}: the one shield is {{'method': 'orca', ...}}")
        values = {k: v for k, v in spec.items() if k != "method"}
        if neighbours is not None and "neighbours" not in values:
            values["neighbours"] = neighbours
        if set(values) != {*cls.LIMITS, "neighbours"}:
            raise ConfigError(f"shield {spec!r}: expected the fields {sorted({*cls.LIMITS, 'neighbours'})}")
        for name, (low, high) in cls.LIMITS.items():
            v = values[name]
            if isinstance(v, bool) or not isinstance(v, int | float) or not low <= v <= high:
                raise ConfigError(f"shield {name} = {v!r}: must be a number in [{low:g}, {high:g}]")
        low_k, high_k = cls.NEIGHBOUR_LIMITS
        k = values.pop("neighbours")
        if isinstance(k, bool) or not isinstance(k, int) or not low_k <= k <= high_k:
            raise ConfigError(f"shield neighbours = {k!r}: must be an integer in [{low_k}, {high_k}]")
        return cls(**{name: float(v) for name, v in values.items()}, neighbours=k)


@dataclass(frozen=True)
class PacedOrcaPolicy:
    """ORCA for this task's vehicles: pace's velocity (``paced_velocity``) through the lag-aware
    ``OrcaShield``."""

    max_speed: float | np.ndarray
    """m/s; a number or (B,) one per row."""
    shield: OrcaShield = OrcaShield()

    def act(self, obs: Observation) -> np.ndarray:
        vmax = _speeds(self.max_speed, len(obs.velocity))
        return self.shield.filter(obs, paced_velocity(obs, vmax), vmax)


def orca_rows(
    obs: Observation,
    preferred: np.ndarray,
    vmax: np.ndarray,
    radius_m: np.ndarray,
    time_horizon_s: float,
    period_s: float,
) -> np.ndarray:
    """(B, 2) m/s: each row's ``orca_velocity`` against its present neighbours, within ``vmax``.

    Args:
        obs: B agents' observations.
        preferred: (B, 2) the velocities they want, m/s.
        vmax, radius_m: (B,) their maximum speeds (m/s) and radii (m).
    """
    neighbour_velocity = obs.velocity[:, None, :] + obs.neighbour_velocity
    out = np.empty_like(preferred)
    for row in range(len(preferred)):
        present = obs.neighbour_present[row]
        out[row] = orca_velocity(
            obs.velocity[row],
            preferred[row],
            obs.neighbour_offset[row, present],
            neighbour_velocity[row, present],
            float(vmax[row]),
            float(radius_m[row]),
            time_horizon_s,
            period_s,
        )
    return within_speed(out, vmax)


def orca_velocity(
    velocity: np.ndarray,
    preferred: np.ndarray,
    offsets: np.ndarray,
    velocities: np.ndarray,
    max_speed: float,
    radius_m: float,
    time_horizon_s: float,
    period_s: float,
) -> tuple[float, float]:
    """One agent's ORCA velocity, m/s, as RVO2 computes it (in single precision).

    Each call is one agent's own small RVO2 simulation: the agent at the origin with its
    velocity, its neighbours at their offsets with theirs, all of radius ``radius_m``; the new
    velocity is RVO2's first step, which is all ORCA decides.

    Args:
        velocity, preferred: (2,) its velocity now and the one it wants.
        offsets, velocities: (M, 2) its neighbours' positions relative to it and their velocities.
        max_speed: m/s.
    """
    import pyrvo  # here, so that the agents import it only when they fly ORCA

    sim = pyrvo.RVOSimulator()
    sim.set_time_step(period_s)
    h = time_horizon_s
    sim.set_agent_defaults(NEIGHBOUR_DIST_M, max(len(offsets), 1), h, h, radius_m, max_speed)
    sim.add_agent((0.0, 0.0))
    sim.set_agent_velocity(0, _pair(velocity))
    for offset, other in zip(offsets, velocities):
        sim.set_agent_velocity(sim.add_agent(_pair(offset)), _pair(other))
    sim.set_agent_pref_velocity(0, _pair(preferred))
    sim.do_step()
    v = sim.get_agent_velocity(0)
    return v.x, v.y


NEIGHBOUR_DIST_M = 1e6
"""RVO2's neighbour range: every neighbour given counts (the observation has chosen them)."""


def _fastest(obs: Observation) -> np.ndarray:
    """(B,) m/s: the speed of the fastest of each agent and its present neighbours (so that both
    of a pair that observe each other take the same radius)."""
    hypot = portable.ufunc("hypot")
    own = hypot(obs.velocity[:, 0], obs.velocity[:, 1])
    theirs = obs.velocity[:, None, :] + obs.neighbour_velocity
    heard = np.where(obs.neighbour_present, hypot(theirs[..., 0], theirs[..., 1]), 0.0)
    return np.maximum(own, np.max(heard, axis=1, initial=0.0))


def _speeds(max_speed: float | np.ndarray, rows: int) -> np.ndarray:
    """(rows,) maximum speeds from a number or one per row."""
    return np.broadcast_to(np.asarray(max_speed, dtype=float), (rows,))


def _pair(v: np.ndarray) -> tuple[float, float]:
    return float(v[0]), float(v[1])


def within_speed(command: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """(B, 2) ``command`` scaled back to each row's ``vmax`` (B,) where it is faster (RVO2 limits
    speeds in single precision: the last bit may pass ``vmax``)."""
    norm = portable.ufunc("hypot")(command[:, 0], command[:, 1])
    return command * np.minimum(1.0, vmax / np.maximum(norm, 1e-9))[:, None]
