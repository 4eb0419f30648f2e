"""Policies: observation in, velocity reference out. The built-in controllers here; the learned
actor (issue 4) implements the same ``Policy`` protocol.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from agents.observation import Observation
from harness.errors import ConfigError

BUILTIN = ("pace",)


class Policy(Protocol):
    def act(self, obs: Observation) -> np.ndarray:
        """(B, 2) north/east velocity references, m/s, each within the policy's maximum speed."""


@dataclass(frozen=True)
class PacePolicy:
    """Each agent paces its speed so that it arrives when the slowest neighbour it hears does.

    With d the own distance to target and D the largest of d and the neighbours' remaining
    distances, the agent flies towards its target at ``max_speed * d / D``: everyone heard
    would arrive together at ``D / max_speed``. Near the target the speed falls off as
    ``arrive_gain * d`` so the vehicle settles inside the goal radius; neighbours closer than
    ``separation_m`` push it away.
    """

    max_speed: float
    """m/s."""
    arrive_gain: float = 0.5
    """1/s: speed per metre to go close to the target."""
    separation_m: float = 3.0
    """Neighbours closer than this repel."""

    def act(self, obs: Observation) -> np.ndarray:
        d = obs.remaining
        slowest = np.max(np.where(obs.neighbour_present, obs.neighbour_remaining, 0.0), axis=1, initial=0.0)
        horizon = np.maximum(np.maximum(d, slowest), 1e-9)
        speed = np.minimum(self.max_speed * d / horizon, self.arrive_gain * d)
        direction = obs.to_target / np.maximum(d, 1e-9)[:, None]
        command = direction * speed[:, None] + self._repulsion(obs)
        norm = np.hypot(command[:, 0], command[:, 1])
        return command * np.minimum(1.0, self.max_speed / np.maximum(norm, 1e-9))[:, None]

    def _repulsion(self, obs: Observation) -> np.ndarray:
        off = obs.neighbour_offset
        dist = np.maximum(np.hypot(off[..., 0], off[..., 1]), 1e-6)
        push = np.where(obs.neighbour_present & (dist < self.separation_m),
                        self.max_speed * (self.separation_m - dist) / self.separation_m, 0.0)
        return -np.sum(off / dist[..., None] * push[..., None], axis=1)


def load_policy(spec: str, max_speed: float) -> Policy:
    """``builtin:NAME`` -> a built-in controller. Policy files are defined by the trainer (issue 4)."""
    if spec.startswith("builtin:"):
        name = spec.removeprefix("builtin:")
        if name == "pace":
            return PacePolicy(max_speed)
        raise ConfigError(f"unknown built-in policy {spec!r}; built-ins: " + ", ".join(f"builtin:{b}" for b in BUILTIN))
    raise ConfigError(f"policy file {spec!r}: exported actors are not supported yet (issue 4 adds them); "
                      "use builtin:pace")
