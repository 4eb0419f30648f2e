"""What an agent observes: its offset to its target, its own velocity, and its k nearest
neighbours within the observation range (zeros where there are fewer).

Batch first throughout: B agents (or environments x agents), M candidate neighbours each. The
agent process builds a batch of one from what it heard; the training environment (issue 4)
builds the same arrays for whole batches, so an agent in flight sees what it saw in training.
The selection is compiled (numba): one pass per row, however large the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from contracts import portable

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
        return portable.ufunc("hypot")(self.to_target[:, 0], self.to_target[:, 1])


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
    b = position.shape[0]
    out = Observation(np.subtract(target, position, dtype=np.float64), np.array(velocity, dtype=np.float64),
                      np.zeros((b, k, 2)), np.zeros((b, k, 2)), np.zeros((b, k)), np.zeros((b, k), dtype=bool))
    arrays = (position, velocity, others_position, others_velocity, others_remaining)
    valid = np.ascontiguousarray(others_valid, dtype=bool)
    _nearest(*(np.ascontiguousarray(a, dtype=np.float64) for a in arrays), valid, float(observation_range_m),
             out.neighbour_offset, out.neighbour_velocity, out.neighbour_remaining, out.neighbour_present)
    return out


@numba.njit(cache=True)
def _nearest(position: FloatArray, velocity: FloatArray, others_position: FloatArray, others_velocity: FloatArray,
             others_remaining: FloatArray, others_valid: FloatArray, observation_range_m: float,
             offset: FloatArray, relative_velocity: FloatArray, remaining: FloatArray, present: FloatArray) -> None:
    """``nearest_row`` for every row."""
    dist = np.empty(others_valid.shape[1])
    for row in range(others_valid.shape[0]):
        nearest_row(position[row], velocity[row], others_position[row], others_velocity[row], others_remaining[row],
                    others_valid[row], observation_range_m, dist, offset[row], relative_velocity[row], remaining[row],
                    present[row])


@numba.njit(inline="always")
def nearest_row(position: FloatArray, velocity: FloatArray, others_position: FloatArray, others_velocity: FloatArray,
                others_remaining: FloatArray, others_valid: FloatArray, observation_range_m: float, dist: FloatArray,
                offset: FloatArray, relative_velocity: FloatArray, remaining: FloatArray, present: FloatArray) -> None:
    """One agent's k slots (``present``'s length): its nearest usable candidates of M, nearest
    first, ties in candidate order; slots left over stay as they are (zeros). ``dist`` (M,) is
    scratch. Compiled code only (``observe`` and the training environment call it)."""
    m, k = others_valid.shape[0], present.shape[0]
    for j in range(m):
        dist[j] = portable.jit_hypot(others_position[j, 0] - position[0], others_position[j, 1] - position[1])
        if not (others_valid[j] and dist[j] <= observation_range_m):
            dist[j] = np.inf
    for slot in range(k):
        best = -1
        for j in range(m):
            if dist[j] < np.inf and (best < 0 or dist[j] < dist[best]):
                best = j
        if best < 0:
            break
        present[slot] = True
        for axis in range(2):
            offset[slot, axis] = others_position[best, axis] - position[axis]
            relative_velocity[slot, axis] = others_velocity[best, axis] - velocity[axis]
        remaining[slot] = others_remaining[best]
        dist[best] = np.inf
