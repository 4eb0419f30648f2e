"""The task's symmetries, for data augmentation: the 8 rotations and reflections of the square
environment about its centre (the dihedral group D4) map an episode onto another episode.

The model's north and east channels are identical and its limits are norms, the environment is
a square centred on 0, and neighbours are ranked by distance: rotating or mirroring every
north/east pair of an observation, a global state and an action gives the observation, state
and action of the rotated or mirrored flight (``tests/test_training.py`` checks it on the
environment). A replay sample can then be shown in any of the 8 frames.
"""

from __future__ import annotations

import torch

D4 = torch.tensor(
    [
        [[1, 0], [0, 1]],
        [[0, -1], [1, 0]],
        [[-1, 0], [0, -1]],
        [[0, 1], [-1, 0]],  # rotations
        [[1, 0], [0, -1]],
        [[-1, 0], [0, 1]],
        [[0, 1], [1, 0]],
        [[0, -1], [-1, 0]],  # reflections
    ],
    dtype=torch.float32,
)
"""(8, 2, 2) matrices acting on (north, east) column vectors."""


def pairs(layout: tuple[str, ...]) -> tuple[list[int], list[int]]:
    """Columns of the north and east components of each vector in ``layout`` (names ending in
    ``_n`` and ``_e``); the other columns are scalars, which no frame changes."""
    north = [i for i, name in enumerate(layout) if name.endswith("_n")]
    return north, [layout.index(layout[i][:-2] + "_e") for i in north]


class Frames:
    """Applies one D4 element per sample to the vector columns of named layouts."""

    def __init__(self, **layouts: tuple[str, ...]) -> None:
        self.columns = {k: pairs(v) for k, v in layouts.items()}

    def apply(self, x: torch.Tensor, layout: str, m: torch.Tensor) -> torch.Tensor:
        """x (B, ..., D) in ``layout``; m (B, 2, 2) -> the transformed copy."""
        north, east = self.columns[layout]
        out = x.clone()
        shape = (x.shape[0],) + (1,) * (x.dim() - 2) + (1,)
        a, b = m[:, 0, 0].reshape(shape), m[:, 0, 1].reshape(shape)
        c, d = m[:, 1, 0].reshape(shape), m[:, 1, 1].reshape(shape)
        n, e = x[..., north], x[..., east]
        out[..., north] = a * n + b * e
        out[..., east] = c * n + d * e
        return out

    def augment(self, batch: dict[str, torch.Tensor], fields: dict[str, str]) -> dict[str, torch.Tensor]:
        """Each sample of ``batch`` in a random frame: ``fields`` maps a batch key to its layout
        name; the other keys (rewards, discounts) are invariant."""
        m = D4[torch.randint(0, len(D4), (next(iter(batch.values())).shape[0],))]
        return {k: self.apply(v, fields[k], m) if k in fields else v for k, v in batch.items()}


def vector_layout(name: str, count: int) -> tuple[str, ...]:
    """A layout of ``count`` (north, east) pairs, e.g. the action's."""
    return tuple(f"{name}{i}_{q}" for i in range(count) for q in ("n", "e"))
