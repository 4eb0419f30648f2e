"""What every agent of a batch of swarms observes, built in one compiled pass.

``agents.learning.env.SwarmNavigation`` keeps E episodes of N agents (arrays ``(E, N, ...)``); each agent
hears the others as they were one step earlier. These build, for all of them at once, the
``contracts.observation`` arrays and feature vectors through the very row functions that the
agent process runs for one agent (``nearest_row``, ``feature_row``), so training sees what flight
sees.
"""

from __future__ import annotations

import numba
import numpy as np

from contracts import portable
from contracts.observation import (
    OWN_FEATURES,
    Observation,
    feature_row,
    nearest_row,
    observation_size,
    observe,
    slot_layout,
)

FloatArray = np.ndarray
PARALLEL_ROWS = 2048
"""Agents (E x N) from which ``observations`` runs on every core."""


def swarm_observation(
    position: FloatArray,
    velocity: FloatArray,
    target: FloatArray,
    heard_position: FloatArray,
    heard_velocity: FloatArray,
    neighbours: int,
    observation_range_m: float,
) -> Observation:
    """Every agent's ``Observation``, flattened to a batch of E * N rows, from each one's own
    ``position``, ``velocity`` and ``target`` and the others' heard states (each (E, N, 2))."""
    e, n = position.shape[:2]
    heard_p, heard_v = np.empty((e, n, n - 1, 2)), np.empty((e, n, n - 1, 2))
    remaining = np.empty((e, n, n - 1))
    heard_candidates(heard_position, heard_velocity, target, heard_p, heard_v, remaining)
    valid = np.ones((e, n, n - 1), dtype=bool)

    def rows(a: np.ndarray) -> np.ndarray:
        return a.reshape((e * n,) + a.shape[2:])

    return observe(
        rows(position),
        rows(velocity),
        rows(target),
        rows(heard_p),
        rows(heard_v),
        rows(remaining),
        rows(valid),
        neighbours,
        observation_range_m,
    )


def swarm_vectors(
    position: FloatArray,
    velocity: FloatArray,
    target: FloatArray,
    heard_position: FloatArray,
    heard_velocity: FloatArray,
    max_speed: FloatArray,
    neighbours: int,
    observation_range_m: float,
    paced: bool = False,
) -> FloatArray:
    """(E, N, D) ``observation_vector(swarm_observation(...), paced=paced)`` in one pass: own
    ``position`` and ``velocity`` (E, N, 3), ``target`` and heard states (E, N, 2), each episode's
    ``max_speed`` (E,); on every core from ``PARALLEL_ROWS`` agents."""
    e, n = position.shape[:2]
    out = np.empty((e, n, observation_size(neighbours, paced)))
    vectors = _swarm_vectors_parallel if e * n >= PARALLEL_ROWS else _swarm_vectors_serial
    width = len(slot_layout(paced))
    vectors(position, velocity, target, heard_position, heard_velocity, max_speed, observation_range_m, width, out)
    return out


@numba.njit(cache=True)
def heard_candidates(
    position: FloatArray,
    velocity: FloatArray,
    target: FloatArray,
    out_position: FloatArray,
    out_velocity: FloatArray,
    out_remaining: FloatArray,
) -> None:
    """``candidates_row`` of every agent: (E, N, 2) in, (E, N, N-1, 2) and (E, N, N-1) out."""
    for e in range(position.shape[0]):
        for i in range(position.shape[1]):
            candidates_row(
                position[e], velocity[e], target[e], i, out_position[e, i], out_velocity[e, i], out_remaining[e, i]
            )


@numba.njit(inline="always")
def candidates_row(
    position: FloatArray,
    velocity: FloatArray,
    target: FloatArray,
    i: int,
    out_position: FloatArray,
    out_velocity: FloatArray,
    out_remaining: FloatArray,
) -> None:
    """Agent ``i``'s candidate neighbours, the others of its episode in index order: their heard
    positions and velocities (N, 2) into (N-1, 2) and their distances to their targets (N-1,)."""
    slot = 0
    for j in range(position.shape[0]):
        if j == i:
            continue
        for axis in range(2):
            out_position[slot, axis] = position[j, axis]
            out_velocity[slot, axis] = velocity[j, axis]
        out_remaining[slot] = portable.jit_hypot(position[j, 0] - target[j, 0], position[j, 1] - target[j, 1])
        slot += 1


@numba.njit(cache=True)
def _vectors_span(
    lo: int,
    hi: int,
    position: FloatArray,
    velocity: FloatArray,
    target: FloatArray,
    heard_position: FloatArray,
    heard_velocity: FloatArray,
    max_speed: FloatArray,
    observation_range_m: float,
    slot_features: int,
    out: FloatArray,
) -> None:
    """``observation_vector(observe(...))`` of every agent of episodes ``lo`` to ``hi - 1`` in
    one pass, through the same row functions: own ``position``, ``velocity`` (E, N, 3), the
    ``target`` and the neighbours' heard states (E, N, 2), each episode's ``max_speed`` (E,)
    into ``out`` (E, N, D), with D's neighbour slots k of ``slot_features`` columns each."""
    n = position.shape[1]
    k = (out.shape[2] - OWN_FEATURES) // slot_features
    cand_p, cand_v, cand_r = np.empty((n - 1, 2)), np.empty((n - 1, 2)), np.empty(n - 1)
    valid, dist = np.ones(n - 1, dtype=np.bool_), np.empty(n - 1)
    offset, rel_v, remaining, present = np.empty((k, 2)), np.empty((k, 2)), np.empty(k), np.empty(k, dtype=np.bool_)
    for e in range(lo, hi):
        for i in range(n):
            candidates_row(heard_position[e], heard_velocity[e], target[e], i, cand_p, cand_v, cand_r)
            offset[:], rel_v[:], remaining[:], present[:] = 0.0, 0.0, 0.0, False
            nearest_row(
                position[e, i, :2],
                velocity[e, i, :2],
                cand_p,
                cand_v,
                cand_r,
                valid,
                observation_range_m,
                dist,
                offset,
                rel_v,
                remaining,
                present,
            )
            feature_row(
                target[e, i, 0] - position[e, i, 0],
                target[e, i, 1] - position[e, i, 1],
                velocity[e, i, :2],
                offset,
                rel_v,
                remaining,
                present,
                max_speed[e],
                observation_range_m,
                slot_features,
                out[e, i],
            )


@numba.njit(cache=True)
def _swarm_vectors_serial(
    position: FloatArray,
    velocity: FloatArray,
    target: FloatArray,
    heard_position: FloatArray,
    heard_velocity: FloatArray,
    max_speed: FloatArray,
    observation_range_m: float,
    slot_features: int,
    out: FloatArray,
) -> None:
    _vectors_span(
        0,
        position.shape[0],
        position,
        velocity,
        target,
        heard_position,
        heard_velocity,
        max_speed,
        observation_range_m,
        slot_features,
        out,
    )


@numba.njit(cache=True, parallel=True)
def _swarm_vectors_parallel(
    position: FloatArray,
    velocity: FloatArray,
    target: FloatArray,
    heard_position: FloatArray,
    heard_velocity: FloatArray,
    max_speed: FloatArray,
    observation_range_m: float,
    slot_features: int,
    out: FloatArray,
) -> None:
    """``_vectors_span`` over spans of episodes on every core (as ``vehicles.dynamics.kernel`` does)."""
    envs = position.shape[0]
    spans = min(envs, 64)
    for j in numba.prange(spans):
        _vectors_span(
            j * envs // spans,
            (j + 1) * envs // spans,
            position,
            velocity,
            target,
            heard_position,
            heard_velocity,
            max_speed,
            observation_range_m,
            slot_features,
            out,
        )
