"""The paper's scenarios as evaluation cases: ``swarm eval``'s table (``agents.learning.evaluate`` flies them)."""

from __future__ import annotations

import numpy as np

from agents.learning.env import EnvConfig
from agents.learning.evaluate import (
    CONFLICT_AGENTS,
    CONFLICT_SPEED,
    RANDOM_AGENTS,
    RANDOM_SPEEDS,
    Case,
    Split,
    conflict_case,
    random_case,
    step_limit,
)
from agents.learning.train_config import VALIDATION_CASES, VALIDATION_SEED
from harness.scenarios.bundled import bundled

TEST_SEED = 2**40 + 17
"""The test split's episodes. Training derives its seeds from its own (``seed + 100 * stage``, and
``10_000`` plus the transitions so far for its evaluations), and selection flies
``VALIDATION_SEED``: none of them comes near 2**40, so no test episode was ever trained on or
picked on."""
SPLITS = ("test", "validation")

PAPER_CASES = (
    ("training", 1.0),
    ("training", 12.0),
    ("high_speed", 12.0),
    ("goal_distances", 8.0),
    ("load_dropoff", 4.0),
    ("triangle_6", 4.0),
    ("line_10", 4.0),
    ("swarm_50", 4.0),
)
"""Bundled scenarios and the speed each is flown at."""


RANDOM_LARGE = ((100, 4.0),)
"""Random swarms beyond ``RANDOM_AGENTS``, at one speed each (N=100 is 100 agents in a 577 m square)."""


def scenario_case(name: str, speed: float, episodes: int) -> Case:
    """The bundled scenario ``name`` flown at ``speed`` m/s, ``episodes`` at once."""
    s = bundled(name)
    starts = np.array([v.start for v in s.vehicles], dtype=float)
    targets = np.array([v.target for v in s.vehicles], dtype=float)
    span = max(np.abs(np.concatenate([starts, targets])).max() * 2 + 10, max(s.environment.size_m))
    distance = np.hypot(*(targets - starts).T).max()
    env = EnvConfig(
        agents=len(starts),
        envs=episodes,
        size_m=(span, span),
        max_speed=speed,
        goal_radius_m=s.goal_radius_m,
        observation_range_m=s.agents.observation_range_m,
        neighbours=s.agents.neighbours,
        max_steps=step_limit(distance, speed),
    )
    payload = np.array([v.payload_kg for v in s.vehicles], dtype=float)
    return Case(f"{name} @{speed:g} m/s", env, starts, targets, payload if payload.any() else None)


def standard_cases(episodes: int = 100) -> list[Case]:
    """The test split's cases: the paper's scenarios, random swarms of every size and speed, the
    large ones (``RANDOM_LARGE``), then the symmetric conflicts of every size (``swarm eval --only
    conflict``: that family alone)."""
    cases = [scenario_case(name, speed, episodes) for name, speed in PAPER_CASES]
    cases += [random_case(n, v, episodes) for n in RANDOM_AGENTS for v in RANDOM_SPEEDS]
    cases += [random_case(n, v, episodes) for n, v in RANDOM_LARGE]
    cases += [conflict_case(n, CONFLICT_SPEED, episodes) for n in CONFLICT_AGENTS]
    return cases


def split(name: str, episodes: int = 100) -> Split:
    """``test`` (what ``swarm eval`` reports by default) or ``validation`` (training's checkpoint
    picks: its random swarms and seed)."""
    if name == "test":
        return Split("test", tuple(standard_cases(episodes)), TEST_SEED)
    if name == "validation":
        return Split("validation", tuple(random_case(n, v, episodes) for n, v in VALIDATION_CASES), VALIDATION_SEED)
    raise ValueError(f"unknown split {name!r}: {', '.join(SPLITS)}")
