"""The paper's task, as every tool judges it: one definition of success.

``swarm run`` (``harness.run.score``), ``swarm eval`` (``agents.learning.evaluate``) and training's
evaluations (``agents.learning.train``) all decide success here: every vehicle within the goal radius of
its target at the same time, **and no collision** in the flight that is scored (a run from its
mission start to its end; an evaluation episode, which ends when the swarm arrives).
"""

from __future__ import annotations

from typing import overload

import numpy as np

COLLISION_DISTANCE_M = 1.0
"""Two vehicles closer than this (centre to centre, 3-D) collide: about two airframe radii."""

NOT_ARRIVED = "not every vehicle in its goal at once"


@overload
def succeeded(arrived: bool, collisions: int) -> bool: ...
@overload
def succeeded(arrived: np.ndarray, collisions: np.ndarray) -> np.ndarray: ...
def succeeded(arrived: bool | np.ndarray, collisions: int | np.ndarray) -> bool | np.ndarray:
    """Success of one flight (or of each of an array of them): ``arrived``, every vehicle in its
    goal at the same time; ``collisions``, how many (or whether any) happened."""
    return (
        np.logical_and(arrived, np.asarray(collisions) == 0)
        if np.ndim(arrived)
        else bool(arrived) and int(collisions) == 0
    )


def failures(arrived: bool, collisions: int) -> list[str]:
    """The conditions of success one flight failed, in words (empty on success)."""
    out = [] if arrived else [NOT_ARRIVED]
    if collisions:
        out.append(f"{collisions} collision{'s' if collisions != 1 else ''}")
    return out
