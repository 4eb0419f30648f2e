"""Policies: observation in, velocity reference out. The built-in controllers here; the learned
actor (``ActorPolicy``) implements the same ``Policy`` protocol.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from agents import policies
from agents.policies import mlp
from agents.policies.baselines import OrcaPolicy, OrcaShield, PacedOrcaPolicy, StraightPolicy, paced_velocity
from contracts import portable
from contracts.errors import ConfigError
from contracts.observation import HORIZON_S, NEAR_M, SPEED_REF_MPS, Observation, observation_layout, observation_vector

FORMAT = "swarm-actor"
VERSION = 4
"""Of exported actor files. 4: the shield says how many neighbours it considers (``neighbours``);
3: an optional ``shield`` and the paced observation (``observation.paced``); 2: near-field offsets
and the maximum speed observed (1 had neither)."""
READABLE = (2, 3, 4)
"""The versions ``ActorPolicy`` reads: a version-2 file has neither shield nor paced observation,
a version-3 file's shield considers the neighbours its network observes."""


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
        command = paced_velocity(obs, self.max_speed, self.arrive_gain) + self._repulsion(obs)
        norm = portable.ufunc("hypot")(command[:, 0], command[:, 1])
        return command * np.minimum(1.0, self.max_speed / np.maximum(norm, 1e-9))[:, None]

    def _repulsion(self, obs: Observation) -> np.ndarray:
        off = obs.neighbour_offset
        dist = np.maximum(portable.ufunc("hypot")(off[..., 0], off[..., 1]), 1e-6)
        push = np.where(
            obs.neighbour_present & (dist < self.separation_m),
            np.reshape(self.max_speed, (-1, 1)) * (self.separation_m - dist) / self.separation_m,
            0.0,
        )
        return -np.sum(off / dist[..., None] * push[..., None], axis=1)


class ActorPolicy:
    """An exported actor (``agents.learning.export``): observation vector -> MLP (ReLU) -> tanh -> times
    the maximum speed, computed by ``agents.policies.mlp`` in a fixed order (the same bits on any CPU).
    An actor whose spec names a ``shield`` (``agents.policies.baselines.OrcaShield``) flies behind it:
    its velocities are what the shield makes of the network's. The network reads the nearest
    ``neighbours`` slots of the observation, the shield the nearest ``shield.neighbours``: the
    observation it is given has ``view`` slots, the larger of the two (``observation_slots``).

    Args:
        path: the ``.npz`` file.
        max_speed: m/s; a number, or (B,) one per row of the observations it will get.

    Raises:
        ConfigError: not an exported actor, another format version, or an observation the code
            does not build (its layout or constants differ from ``agents.learning.env``'s).
    """

    def __init__(self, path: str | Path, max_speed: float | np.ndarray) -> None:
        try:
            with np.load(path, allow_pickle=False) as f:
                self.spec = json.loads(str(f["spec"]))
                count = sum(1 for k in f.files if k.startswith("w"))
                layers = [(f[f"w{i}"], f[f"b{i}"]) for i in range(count)]
        except (OSError, ValueError, KeyError) as exc:
            raise ConfigError(f"policy file {str(path)!r} is not an exported actor: {exc}") from None
        if self.spec.get("format") != FORMAT or self.spec.get("version") not in READABLE:
            raise ConfigError(
                f"policy file {str(path)!r}: unknown format {self.spec.get('format')!r} "
                f"version {self.spec.get('version')!r} (expected {FORMAT} {' or '.join(map(str, READABLE))})"
            )
        observation = self.spec.get("observation", {})
        self.neighbours = int(observation.get("neighbours", -1))
        self.offset_scale_m = float(observation.get("offset_scale_m", "nan"))
        self.paced = observation.get("paced", False)
        if not isinstance(self.paced, bool):
            raise ConfigError(f"policy file {str(path)!r}: observation paced = {self.paced!r}, not true or false")
        _check_observation(path, observation, self.neighbours, self.paced)
        legacy = self.neighbours if self.spec["version"] < 4 else None
        try:
            self.shield = None if self.spec.get("shield") is None else OrcaShield.from_spec(self.spec["shield"], legacy)
        except ConfigError as exc:
            raise ConfigError(f"policy file {str(path)!r}: {exc}") from None
        self.view = self.neighbours if self.shield is None else max(self.neighbours, self.shield.neighbours)
        """The neighbour slots it reads: its network's, or its shield's where that considers more."""
        self.weights = tuple(np.ascontiguousarray(w, dtype=np.float32) for w, _ in layers)
        self.biases = tuple(np.ascontiguousarray(b, dtype=np.float32) for _, b in layers)
        _check_shapes(path, self.weights, self.biases, len(observation_layout(self.neighbours, self.paced)))
        self.max_speed = np.asarray(max_speed, dtype=float)
        self.forward(np.zeros((1, self.weights[0].shape[0])))  # compiled (or loaded) now, not at the first tick

    def vector(self, obs: Observation) -> np.ndarray:
        """(B, D) the actor's input, laid out as its spec says, from the nearest ``neighbours``
        slots of ``obs`` (which has at least that many)."""
        if obs.slots < self.neighbours:
            raise _neighbours_differ(self.neighbours, obs.slots)
        return observation_vector(obs.nearest(self.neighbours), self.max_speed, self.offset_scale_m, self.paced)

    def forward(self, vec: np.ndarray) -> np.ndarray:
        """(B, D) -> (B, 2) normalized actions in [-1, 1], float64."""
        return mlp.forward(vec, self.weights, self.biases)

    def wanted(self, obs: Observation) -> np.ndarray:
        """(B, 2) m/s: the network's velocities, before any shield."""
        return self.forward(self.vector(obs)) * self.max_speed.reshape(-1, 1)  # (B, 2) x (1 or B, 1)

    def decide(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """(B, 2) m/s twice: what the network wants, and what it flies (the same without a
        shield). ``obs`` has ``view`` slots; ``ConfigError`` otherwise."""
        if obs.slots != self.view:
            raise ConfigError(
                f"the policy observes {self.neighbours} neighbours and reads {self.view} slots, the observation has "
                f"{obs.slots}: set agents.neighbours = {self.neighbours}"
            )
        wanted = self.wanted(obs)
        return wanted, wanted if self.shield is None else self.shield.filter(obs, wanted, self.max_speed)

    def act(self, obs: Observation) -> np.ndarray:
        return self.decide(obs)[1]


def observation_slots(policy: Policy, neighbours: int) -> int:
    """The neighbour slots to observe for ``policy`` where the agents observe ``neighbours``:
    those, or an actor's ``view`` (its shield may consider more). ``ConfigError`` where an actor's
    network observes another number than the agents."""
    if not isinstance(policy, ActorPolicy):
        return neighbours
    if policy.neighbours != neighbours:
        raise _neighbours_differ(policy.neighbours, neighbours)
    return policy.view


def _neighbours_differ(policy: int, agents: int) -> ConfigError:
    return ConfigError(
        f"the policy observes {policy} neighbours, the agents {agents}: set agents.neighbours = {policy}"
    )


def _check_observation(path: str | Path, observation: dict, neighbours: int, paced: bool) -> None:
    """Refuse an actor trained on another observation than ``agents.learning.env`` builds, naming what differs."""
    if neighbours < 0:
        raise ConfigError(f"policy file {str(path)!r}: its spec does not say how many neighbours it observes")
    stored, code = list(observation.get("layout", [])), list(observation_layout(neighbours, paced))
    if stored != code:
        missing = [c for c in code if c not in stored]
        extra = [c for c in stored if c not in code]
        first = next((i for i, (a, b) in enumerate(zip(stored, code)) if a != b), min(len(stored), len(code)))
        raise ConfigError(
            f"policy file {str(path)!r}: its observation layout differs from the code's at column {first} "
            f"({len(stored)} columns stored, {len(code)} built); missing {missing or 'none'}, "
            f"unknown {extra or 'none'}" + ("" if missing or extra else ", same names in another order")
        )
    for key, value in (("horizon_s", HORIZON_S), ("near_m", NEAR_M), ("speed_ref_mps", SPEED_REF_MPS)):
        if observation.get(key) != value:
            raise ConfigError(
                f"policy file {str(path)!r}: observation {key} = {observation.get(key)!r}, the code builds {value!r}"
            )


def _check_shapes(
    path: str | Path, weights: tuple[np.ndarray, ...], biases: tuple[np.ndarray, ...], inputs: int
) -> None:
    """Layers that chain from ``inputs`` columns to 2 outputs, with finite values."""
    width = inputs
    for i, (w, b) in enumerate(zip(weights, biases)):
        if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
            raise ConfigError(
                f"policy file {str(path)!r}: layer {i} has weights {w.shape} and bias {b.shape}, after {width} inputs"
            )
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise ConfigError(f"policy file {str(path)!r}: layer {i} holds NaN or infinite values")
        width = w.shape[1]
    if width != 2:
        raise ConfigError(f"policy file {str(path)!r}: {width} outputs, an actor has 2 (north, east)")


def policy_file(spec: str) -> Path | None:
    """The actor file a policy spec names (None for built-in controllers)."""
    return None if spec.startswith(policies.BUILTIN_PREFIX) else _actor_file(spec)


def _actor_file(spec: str) -> Path:
    """The actor file of a ``bundled:NAME`` spec or a path; ``ConfigError`` for a missing bundled one."""
    if spec.startswith(policies.PREFIX):
        found = policies.path(spec)
        if found is None:
            raise ConfigError(f"no bundled policy {spec!r}; bundled: {', '.join(policies.names()) or 'none'}")
        return found
    return Path(spec)


def load_policy(spec: str, max_speed: float | np.ndarray) -> Policy:
    """``builtin:NAME`` -> a built-in controller; ``bundled:NAME`` or a path -> an exported actor."""
    if spec.startswith(policies.BUILTIN_PREFIX):
        builtin = {
            policies.PACE: PacePolicy,
            policies.ORCA: OrcaPolicy,
            policies.PACED_ORCA: PacedOrcaPolicy,
            policies.STRAIGHT: StraightPolicy,
        }
        if spec in builtin:
            return builtin[spec](max_speed)
        raise ConfigError(f"unknown built-in policy {spec!r}; built-ins: {', '.join(policies.BUILTINS)}")
    return ActorPolicy(_actor_file(spec), max_speed)
