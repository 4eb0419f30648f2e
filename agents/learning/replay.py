"""A ring buffer of swarm transitions (float32, batch first), sampled uniformly as torch tensors,
and ``NStep``, which turns the one-step transitions of E environments into n-step ones.

A stored transition carries its own ``discount``: the factor of the bootstrapped value in its
target, ``gamma ** m`` after ``m`` rewards, 0 where the episode terminated within them. The
learner's target is then ``reward + discount * Q'(next)`` whatever n was.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

FIELDS = ("obs", "state", "action", "reward", "next_obs", "next_state", "discount")


class ReplayBuffer:
    """Holds up to ``capacity`` transitions of a swarm of N agents.

    Args:
        shapes: per-transition shape of each field in ``FIELDS``, e.g. ``obs`` (N, D).
    """

    def __init__(self, capacity: int, shapes: dict[str, tuple[int, ...]], seed: int) -> None:
        self.capacity = capacity
        self.data = {k: np.zeros((capacity,) + shapes[k], dtype=np.float32) for k in FIELDS}
        self.size = 0
        self.cursor = 0
        self.rng = np.random.default_rng(seed)

    def add(self, **fields: np.ndarray) -> None:
        """Append a batch: each field (B, *shape)."""
        b = len(fields["obs"])
        idx = (self.cursor + np.arange(b)) % self.capacity
        for k in FIELDS:
            self.data[k][idx] = fields[k]
        self.cursor = int((self.cursor + b) % self.capacity)
        self.size = min(self.size + b, self.capacity)

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        idx = self.rng.integers(0, self.size, batch_size)
        return {k: torch.from_numpy(v[idx]) for k, v in self.data.items()}

    def save(self, path: Path) -> None:
        arrays: dict[str, Any] = {k: v[: self.size] for k, v in self.data.items()}
        np.savez(path, size=self.size, cursor=self.cursor, **arrays)

    def load(self, path: Path) -> None:
        with np.load(path) as f:
            self.size, self.cursor = int(f["size"]), int(f["cursor"])
            for k in FIELDS:
                self.data[k][: self.size] = f[k]


@dataclass
class _Start:
    """A transition begun ``steps`` steps ago in each of E environments, not yet stored."""

    fields: dict[str, np.ndarray]
    """``obs``, ``state`` and ``action`` of the step it starts at, (E, ...) each; the other
    fields come from where it ends."""
    reward: np.ndarray
    """(E, N) discounted sum of the rewards so far."""
    discount: np.ndarray
    """(E,) gamma ** steps."""
    open: np.ndarray
    """(E,) bool: not yet stored."""
    steps: int = 0


class NStep:
    """Accumulates E parallel environments' steps into n-step transitions (n = 1: the steps
    themselves). A transition ends after n steps or where its episode ends first: terminated
    (discount 0) or truncated (bootstrapped from the last observation, discount gamma ** m)."""

    def __init__(self, n: int, gamma: float) -> None:
        if n < 1:
            raise ValueError("n must be >= 1")
        self.n, self.gamma = n, gamma
        self.window: deque[_Start] = deque()

    def clear(self) -> None:
        """Drop the transitions not yet complete (the environments were all reset)."""
        self.window.clear()

    def push(
        self,
        *,
        obs: np.ndarray,
        state: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        next_state: np.ndarray,
        terminated: np.ndarray,
        ended: np.ndarray,
    ) -> dict[str, np.ndarray]:
        """Add one step of E environments (fields (E, ...); ``terminated`` and ``ended`` (E,)
        bool, ``ended`` = terminated or truncated). Returns the transitions completed by it, as
        ``ReplayBuffer.add`` takes them (B rows, B <= E * n)."""
        e = len(obs)
        self.window.append(
            _Start(
                {"obs": obs, "state": state, "action": action},
                np.zeros(reward.shape),
                np.ones(e),
                np.ones(e, dtype=bool),
            )
        )
        done: list[dict[str, np.ndarray]] = []
        for s in self.window:
            s.reward += s.discount[:, None] * reward
            s.discount *= self.gamma
            s.steps += 1
            complete = s.open & (ended | (s.steps == self.n))
            if complete.any():
                done.append(
                    {
                        **{k: v[complete] for k, v in s.fields.items()},
                        "reward": s.reward[complete],
                        "next_obs": next_obs[complete],
                        "next_state": next_state[complete],
                        "discount": np.where(terminated[complete], 0.0, s.discount[complete]),
                    }
                )
                s.open &= ~complete
        while self.window and not self.window[0].open.any():
            self.window.popleft()
        return {k: np.concatenate([d[k] for d in done]) for k in FIELDS} if done else {}
