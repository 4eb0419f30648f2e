"""Policies: observation in, velocity reference out. The built-in controllers here; the learned
actor (issue 4) implements the same ``Policy`` protocol.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from agents import policies
from agents.env import observation_vector
from agents.observation import Observation
from harness.errors import ConfigError

BUILTIN = ("pace",)
FORMAT = "swarm-actor"
VERSION = 2
"""Of exported actor files. 2: near-field offsets and the maximum speed observed (1 had neither)."""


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

    max_speed: float | np.ndarray
    """m/s; a number or (B,) one per row."""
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
                        np.reshape(self.max_speed, (-1, 1)) * (self.separation_m - dist) / self.separation_m, 0.0)
        return -np.sum(off / dist[..., None] * push[..., None], axis=1)


class ActorPolicy:
    """An exported actor (``agents.export``), run with numpy: observation vector -> MLP (ReLU)
    -> tanh -> times the maximum speed.

    Args:
        path: the ``.npz`` file.
        max_speed: m/s; a number, or (B,) one per row of the observations it will get.
    """

    def __init__(self, path: str | Path, max_speed: float | np.ndarray) -> None:
        try:
            with np.load(path, allow_pickle=False) as f:
                self.spec = json.loads(str(f["spec"]))
                count = sum(1 for k in f.files if k.startswith("w"))
                self.layers = [(f[f"w{i}"], f[f"b{i}"]) for i in range(count)]
        except (OSError, ValueError, KeyError) as exc:
            raise ConfigError(f"policy file {str(path)!r} is not an exported actor: {exc}") from None
        if self.spec.get("format") != FORMAT or self.spec.get("version") != VERSION:
            raise ConfigError(f"policy file {str(path)!r}: unknown format {self.spec.get('format')!r} "
                              f"version {self.spec.get('version')!r} (expected {FORMAT} {VERSION})")
        self.neighbours = int(self.spec["observation"]["neighbours"])
        self.offset_scale_m = float(self.spec["observation"]["offset_scale_m"])
        self.max_speed = np.asarray(max_speed, dtype=float)

    def vector(self, obs: Observation) -> np.ndarray:
        """(B, D) the actor's input, laid out as its spec says."""
        if obs.neighbour_offset.shape[1] != self.neighbours:
            raise ConfigError(f"the policy observes {self.neighbours} neighbours, the agents "
                              f"{obs.neighbour_offset.shape[1]}: set agents.neighbours = {self.neighbours}")
        return observation_vector(obs, self.max_speed, self.offset_scale_m)

    def forward(self, vec: np.ndarray) -> np.ndarray:
        """(B, D) -> (B, 2) normalized actions in [-1, 1]."""
        x = vec.astype(np.float32)
        for w, b in self.layers[:-1]:
            x = np.maximum(x @ w + b, 0.0)
        w, b = self.layers[-1]
        return np.tanh(x @ w + b)

    def act(self, obs: Observation) -> np.ndarray:
        speed = np.broadcast_to(self.max_speed.reshape(-1, 1), (len(obs.to_target), 1))
        return self.forward(self.vector(obs)).astype(float) * speed


def policy_file(spec: str) -> Path | None:
    """The actor file a policy spec names (None for built-in controllers)."""
    if spec.startswith("builtin:"):
        return None
    if spec.startswith(policies.PREFIX):
        found = policies.path(spec)
        if found is None:
            raise ConfigError(f"no bundled policy {spec!r}; bundled: {', '.join(policies.names()) or 'none'}")
        return found
    return Path(spec)


def load_policy(spec: str, max_speed: float) -> Policy:
    """``builtin:NAME`` -> a built-in controller; ``bundled:NAME`` or a path -> an exported actor."""
    if spec.startswith("builtin:"):
        name = spec.removeprefix("builtin:")
        if name == "pace":
            return PacePolicy(max_speed)
        raise ConfigError(f"unknown built-in policy {spec!r}; built-ins: " + ", ".join(f"builtin:{b}" for b in BUILTIN))
    return ActorPolicy(policy_file(spec), max_speed)
