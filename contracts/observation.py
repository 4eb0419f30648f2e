"""What an agent observes, and the layout of the feature vector its actor reads.

``observe``: its offset to its target, its own velocity, and its k nearest neighbours within
the observation range (zeros where there are fewer). ``observation_vector``: those as the
actor's input, ``OBS_LAYOUT`` then ``NEIGHBOUR_LAYOUT`` per neighbour slot (the named columns).

Batch first throughout: B agents (or environments x agents), M candidate neighbours each. The
agent process builds a batch of one from what it heard; the training environment
(``agents.learning.env``) builds the same arrays for whole batches through the same row functions, so an
agent in flight sees what it saw in training. Compiled (numba): one pass per row, however large
the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from contracts import portable

FloatArray = np.ndarray


def _contiguous(a: FloatArray) -> FloatArray:
    """``a`` as a C-contiguous float64 array (what the compiled functions take)."""
    return np.ascontiguousarray(a, dtype=np.float64)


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

    @property
    def slots(self) -> int:
        """k, the neighbour slots of each row."""
        return int(self.neighbour_present.shape[1])

    def nearest(self, k: int) -> Observation:
        """The same rows with only their first ``k`` neighbour slots (``k <= slots``). The slots
        are filled nearest first, so this is exactly the observation of k neighbours: a policy
        whose network sees 2 and whose shield sees 8 is given one observation of 8."""
        if k > self.slots:
            raise ValueError(f"{k} neighbour slots asked of an observation of {self.slots}")
        if k == self.slots:
            return self
        return Observation(
            self.to_target,
            self.velocity,
            self.neighbour_offset[:, :k],
            self.neighbour_velocity[:, :k],
            self.neighbour_remaining[:, :k],
            self.neighbour_present[:, :k],
        )


def observe(
    position: FloatArray,
    velocity: FloatArray,
    target: FloatArray,
    others_position: FloatArray,
    others_velocity: FloatArray,
    others_remaining: FloatArray,
    others_valid: FloatArray,
    k: int,
    observation_range_m: float,
) -> Observation:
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
    out = Observation(
        np.subtract(target, position, dtype=np.float64),
        np.array(velocity, dtype=np.float64),
        np.zeros((b, k, 2)),
        np.zeros((b, k, 2)),
        np.zeros((b, k)),
        np.zeros((b, k), dtype=bool),
    )
    f = _contiguous
    valid = np.ascontiguousarray(others_valid, dtype=bool)
    _nearest(
        f(position),
        f(velocity),
        f(others_position),
        f(others_velocity),
        f(others_remaining),
        valid,
        float(observation_range_m),
        out.neighbour_offset,
        out.neighbour_velocity,
        out.neighbour_remaining,
        out.neighbour_present,
    )
    return out


@numba.njit(cache=True)
def _nearest(
    position: FloatArray,
    velocity: FloatArray,
    others_position: FloatArray,
    others_velocity: FloatArray,
    others_remaining: FloatArray,
    others_valid: FloatArray,
    observation_range_m: float,
    offset: FloatArray,
    relative_velocity: FloatArray,
    remaining: FloatArray,
    present: FloatArray,
) -> None:
    """``nearest_row`` for every row."""
    dist = np.empty(others_valid.shape[1])
    for row in range(others_valid.shape[0]):
        nearest_row(
            position[row],
            velocity[row],
            others_position[row],
            others_velocity[row],
            others_remaining[row],
            others_valid[row],
            observation_range_m,
            dist,
            offset[row],
            relative_velocity[row],
            remaining[row],
            present[row],
        )


@numba.njit(inline="always")
def nearest_row(
    position: FloatArray,
    velocity: FloatArray,
    others_position: FloatArray,
    others_velocity: FloatArray,
    others_remaining: FloatArray,
    others_valid: FloatArray,
    observation_range_m: float,
    dist: FloatArray,
    offset: FloatArray,
    relative_velocity: FloatArray,
    remaining: FloatArray,
    present: FloatArray,
) -> None:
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


HORIZON_S = 10.0
"""Far field: offsets to the target saturate at ``max_speed * HORIZON_S``; beyond, only the
direction counts, so that a policy trained in 100 m works in larger environments."""
NEAR_M = 10.0
"""Near field: target and neighbour offsets also appear as direction x min(d / NEAR_M, 1), in
metres, which resolves the 2 m goal and the 1 m collision distance at every speed. Without it a
policy stopped at the same speed-normalized distance at every speed: 1.3 m from its target at
1 m/s, 14 m at 12 m/s (docs/results.md)."""
SPEED_REF_MPS = 12.0
"""The maximum speed is observed as ``max_speed / SPEED_REF_MPS``: braking takes metres that
grow with the square of the speed, so one policy for 1 to 12 m/s must know which it flies."""
OBS_LAYOUT = ("target_far_n", "target_far_e", "target_near_n", "target_near_e", "velocity_n", "velocity_e", "max_speed")
NEIGHBOUR_LAYOUT = ("offset_n", "offset_e", "offset_near_n", "offset_near_e", "relvel_n", "relvel_e")
PACE_FEATURE = "pace"
"""The paced layout's extra column per neighbour slot (``observation_layout(k, paced=True)``): the
own distance to go over the larger of it and the neighbour's, in [0, 1]. Below 1 the neighbour
has farther to go: an agent that paces (``agents.policies.baselines.paced_velocity``) slows by the
smallest of these."""
# The layouts' columns as ints for the compiled feature builder (each pair is north, east).
_FAR, _NEAR, _VELOCITY, _SPEED = (
    OBS_LAYOUT.index(f) for f in ("target_far_n", "target_near_n", "velocity_n", "max_speed")
)
_OFFSET, _OFFSET_NEAR, _RELVEL = (NEIGHBOUR_LAYOUT.index(f) for f in ("offset_n", "offset_near_n", "relvel_n"))
_PACE = len(NEIGHBOUR_LAYOUT)
OWN_FEATURES, SLOT_FEATURES = len(OBS_LAYOUT), len(NEIGHBOUR_LAYOUT)


def slot_layout(paced: bool = False) -> tuple[str, ...]:
    """The columns of one neighbour slot: ``NEIGHBOUR_LAYOUT``, and ``PACE_FEATURE`` if ``paced``."""
    return NEIGHBOUR_LAYOUT + ((PACE_FEATURE,) if paced else ())


def observation_layout(neighbours: int, paced: bool = False) -> tuple[str, ...]:
    """The names of ``observation_vector``'s columns."""
    return OBS_LAYOUT + tuple(f"neighbour{j}_{q}" for j in range(neighbours) for q in slot_layout(paced))


def observation_size(neighbours: int, paced: bool = False) -> int:
    return len(observation_layout(neighbours, paced))


def observation_vector(
    obs: Observation, max_speed: float | FloatArray, observation_range_m: float, paced: bool = False
) -> FloatArray:
    """(B, 7 + 6 k) features (7 + 7 k if ``paced``), ``OBS_LAYOUT`` then ``slot_layout(paced)`` per
    neighbour slot: target offset saturated at ``max_speed * HORIZON_S`` (2) and at ``NEAR_M``
    (2), own velocity / max_speed (2), max_speed / SPEED_REF_MPS (1); per slot: offset /
    observation range (2), offset saturated at ``NEAR_M`` (2), relative velocity / max_speed (2),
    if ``paced`` the ``PACE_FEATURE`` (1); zeros where a slot is empty. ``max_speed``: a number or
    (B,). The agent process and the exported actor use this."""
    b, k = obs.neighbour_present.shape
    vmax = np.asarray(max_speed, dtype=np.float64).reshape(-1)
    vmax = np.ascontiguousarray(vmax if vmax.shape == (b,) else np.broadcast_to(vmax, (b,)))
    out = np.empty((b, observation_size(k, paced)))
    f = _contiguous
    _features(
        f(obs.to_target),
        f(obs.velocity),
        f(obs.neighbour_offset),
        f(obs.neighbour_velocity),
        f(obs.neighbour_remaining),
        np.ascontiguousarray(obs.neighbour_present, dtype=bool),
        vmax,
        float(observation_range_m),
        len(slot_layout(paced)),
        out,
    )
    return out


def warm_up() -> None:
    """Compile the observation (``observe``, ``observation_vector``) as an agent process runs
    it, or load it from numba's cache (see ``vehicles.dynamics.model.warm_up``)."""
    one, none = np.zeros((1, 2)), np.zeros((1, 0, 2))
    obs = observe(one, one, one, none, none, np.zeros((1, 0)), np.zeros((1, 0), dtype=bool), 2, 1.0)
    observation_vector(obs, 1.0, 1.0)


@numba.njit(inline="always")
def _saturated(n: float, e: float, scale: float) -> tuple[float, float]:
    """The offset (n, e) as direction x min(|offset| / scale, 1); 0 for a zero offset."""
    d = portable.jit_hypot(n, e)
    ratio = d / scale
    if ratio > 1.0:
        ratio = 1.0
    f = ratio / (d if d > 1e-9 else 1e-9)
    return n * f, e * f


@numba.njit(cache=True)
def _features(
    to_target: FloatArray,
    velocity: FloatArray,
    offset: FloatArray,
    relative_velocity: FloatArray,
    remaining: FloatArray,
    present: FloatArray,
    vmax: FloatArray,
    observation_range_m: float,
    slot_features: int,
    out: FloatArray,
) -> None:
    """``observation_vector`` row by row into ``out`` (B, D)."""
    for row in range(out.shape[0]):
        feature_row(
            to_target[row, 0],
            to_target[row, 1],
            velocity[row],
            offset[row],
            relative_velocity[row],
            remaining[row],
            present[row],
            vmax[row],
            observation_range_m,
            slot_features,
            out[row],
        )


@numba.njit(inline="always")
def feature_row(
    to_target_n: float,
    to_target_e: float,
    velocity: FloatArray,
    offset: FloatArray,
    relative_velocity: FloatArray,
    remaining: FloatArray,
    present: FloatArray,
    vmax: float,
    observation_range_m: float,
    slot_features: int,
    out: FloatArray,
) -> None:
    """One observation vector ``out`` (D,), in the layouts' column order, from an agent's target
    offset, velocity (2,), neighbour slots (offsets and relative velocities (k, 2), remaining
    distances and presence (k,)) and maximum speed; ``slot_features`` columns per slot (the
    paced layout's ``PACE_FEATURE`` where it is ``SLOT_FEATURES + 1``)."""
    out[_FAR], out[_FAR + 1] = _saturated(to_target_n, to_target_e, vmax * HORIZON_S)
    out[_NEAR], out[_NEAR + 1] = _saturated(to_target_n, to_target_e, NEAR_M)
    out[_VELOCITY], out[_VELOCITY + 1] = velocity[0] / vmax, velocity[1] / vmax
    out[_SPEED] = vmax / SPEED_REF_MPS
    paced = slot_features > SLOT_FEATURES
    own_remaining = portable.jit_hypot(to_target_n, to_target_e) if paced else 0.0
    for slot in range(offset.shape[0]):
        c = OWN_FEATURES + slot * slot_features
        on, oe = offset[slot, 0], offset[slot, 1]
        out[c + _OFFSET], out[c + _OFFSET + 1] = on / observation_range_m, oe / observation_range_m
        out[c + _OFFSET_NEAR], out[c + _OFFSET_NEAR + 1] = _saturated(on, oe, NEAR_M)
        out[c + _RELVEL], out[c + _RELVEL + 1] = relative_velocity[slot, 0] / vmax, relative_velocity[slot, 1] / vmax
        if paced:
            out[c + _PACE] = _pace(own_remaining, remaining[slot]) if present[slot] else 0.0


@numba.njit(inline="always")
def _pace(own: float, other: float) -> float:
    """``PACE_FEATURE``: own / max(own, other), 0 at the target."""
    larger = own if own >= other else other
    return own / larger if larger > 1e-9 else 0.0
