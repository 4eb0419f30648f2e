"""A ring buffer of swarm transitions (float32, batch first), sampled uniformly as torch tensors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

FIELDS = ("obs", "state", "action", "reward", "next_obs", "next_state", "done")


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
        np.savez(path, size=self.size, cursor=self.cursor, **{k: v[: self.size] for k, v in self.data.items()})

    def load(self, path: Path) -> None:
        with np.load(path) as f:
            self.size, self.cursor = int(f["size"]), int(f["cursor"])
            for k in FIELDS:
                self.data[k][: self.size] = f[k]
