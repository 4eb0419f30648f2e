"""The classic baselines, as policies of the agents' protocol (``agents.policy.Policy``).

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

Both depend only on what one agent observes, so a decision in ``swarm run`` (a batch of one) is
the same as in the batched evaluation. RVO2 computes in single precision with IEEE operations only
(square roots, no transcendental functions), and the ``pyrvo`` wheel uses baseline x86-64
instructions (no FMA): the same bits on any x86-64 CPU. ``tests/test_baselines.py`` checks it
against a plain-Python ORCA.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contracts import portable
from contracts.observation import Observation

ARRIVE_GAIN = 0.5
"""1/s: near its target a baseline flies at this times the distance to go (it slows within 2 s of
the target at full speed), so that it settles inside the goal radius."""


def preferred_velocity(obs: Observation, max_speed: float | np.ndarray) -> np.ndarray:
    """(B, 2) m/s: straight at the target at ``min(max_speed, ARRIVE_GAIN * distance)``."""
    d = obs.remaining
    speed = np.minimum(max_speed, ARRIVE_GAIN * d)
    return obs.to_target * (speed / np.maximum(d, 1e-9))[:, None]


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
    made collision-free against its observed neighbours for ``time_horizon_s``.

    Each row is one agent's own small RVO2 simulation: the agent at the origin with its velocity,
    its present neighbours at their offsets with their velocities. The agent's new velocity is
    RVO2's first step, which is all ORCA decides.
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
        preferred = preferred_velocity(obs, self.max_speed)
        vmax = np.broadcast_to(np.asarray(self.max_speed, dtype=float), (len(preferred),))
        neighbour_velocity = obs.velocity[:, None, :] + obs.neighbour_velocity
        out = np.empty_like(preferred)
        for row in range(len(preferred)):
            present = obs.neighbour_present[row]
            out[row] = self.velocity(
                obs.velocity[row],
                preferred[row],
                obs.neighbour_offset[row, present],
                neighbour_velocity[row, present],
                float(vmax[row]),
            )
        return _within(out, vmax)

    def velocity(
        self,
        velocity: np.ndarray,
        preferred: np.ndarray,
        offsets: np.ndarray,
        velocities: np.ndarray,
        max_speed: float,
    ) -> tuple[float, float]:
        """One agent's ORCA velocity, m/s, as RVO2 computes it (in single precision).

        Args:
            velocity, preferred: (2,) its velocity now and the one it wants.
            offsets, velocities: (M, 2) its neighbours' positions relative to it and their velocities.
            max_speed: m/s.
        """
        import pyrvo  # here, so that the agents import it only when they fly ORCA

        sim = pyrvo.RVOSimulator()
        sim.set_time_step(self.period_s)
        horizon = self.time_horizon_s
        sim.set_agent_defaults(NEIGHBOUR_DIST_M, max(len(offsets), 1), horizon, horizon, self.radius_m, max_speed)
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


def _pair(v: np.ndarray) -> tuple[float, float]:
    return float(v[0]), float(v[1])


def _within(command: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """RVO2 limits speeds in single precision: the last bit may pass ``vmax``; scale back to it."""
    norm = portable.ufunc("hypot")(command[:, 0], command[:, 1])
    return command * np.minimum(1.0, vmax / np.maximum(norm, 1e-9))[:, None]
