"""What an agent observes: its offset to its target, its own velocity, and its k nearest
neighbours within the observation range (zeros where there are fewer).

Batch first throughout: B agents (or environments x agents), M candidate neighbours each. The
agent process builds a batch of one from what it heard; the training environment (issue 4)
builds the same arrays for whole batches, so an agent in flight sees what it saw in training.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FloatArray = np.ndarray


@dataclass(frozen=True)
class Observation:
    """One observation per row.

    Attributes:
        to_target: (B, 2) target minus own position, north/east, m.
        velocity: (B, 2) own velocity, m/s.
        neighbour_offset: (B, k, 2) neighbour position minus own, nearest first; 0 where absent.
        neighbour_velocity: (B, k, 2) neighbour velocity minus own; 0 where absent.
        neighbour_remaining: (B, k) neighbour's distance to its own target, m; 0 where absent.
        neighbour_present: (B, k) True where a neighbour fills the slot.
    """

    to_target: FloatArray
    velocity: FloatArray
    neighbour_offset: FloatArray
    neighbour_velocity: FloatArray
    neighbour_remaining: FloatArray
    neighbour_present: FloatArray

    @property
    def remaining(self) -> FloatArray:
        """(B,) own distance to target, m."""
        return np.hypot(self.to_target[:, 0], self.to_target[:, 1])


def observe(position: FloatArray, velocity: FloatArray, target: FloatArray, others_position: FloatArray,
            others_velocity: FloatArray, others_remaining: FloatArray, others_valid: FloatArray, k: int,
            observation_range_m: float) -> Observation:
    """Build observations.

    Args:
        position, velocity, target: (B, 2) own state and target.
        others_position, others_velocity: (B, M, 2) candidate neighbours (never the agent itself).
        others_remaining: (B, M) their distances to their own targets.
        others_valid: (B, M) bool, False for padding.
        k: neighbour slots.
        observation_range_m: candidates farther than this are not observed.
    """
    offset = others_position - position[:, None, :]
    dist = np.hypot(offset[..., 0], offset[..., 1])
    usable = others_valid & (dist <= observation_range_m)
    key = np.where(usable, dist, np.inf)
    b, m = key.shape
    slots = min(k, m)
    order = np.argsort(key, axis=1, kind="stable")[:, :slots]
    rows = np.arange(b)[:, None]
    present = np.zeros((b, k), dtype=bool)
    present[:, :slots] = usable[rows, order]
    out_offset = np.zeros((b, k, 2))
    out_velocity = np.zeros((b, k, 2))
    out_remaining = np.zeros((b, k))
    out_offset[:, :slots] = np.where(present[:, :slots, None], offset[rows, order], 0.0)
    rel_v = others_velocity - velocity[:, None, :]
    out_velocity[:, :slots] = np.where(present[:, :slots, None], rel_v[rows, order], 0.0)
    out_remaining[:, :slots] = np.where(present[:, :slots], others_remaining[rows, order], 0.0)
    return Observation(target - position, velocity.copy(), out_offset, out_velocity, out_remaining, present)
