"""The shield's cost per decision: the bundled network alone against the network behind ORCA's
shield (``agents.policies.baselines.OrcaShield``) considering 2, 8 (all an agent hears) and 10
neighbours (RVO2's default), all of them present and within range, measured in the same run.

    python bench/bench_shield.py [--repeats 5000]

Prints p50 and p90 in microseconds per decision at batch 1 (one agent per process), and each
one's ratio to the network alone (the baseline).
"""

from __future__ import annotations

import argparse

import numpy as np
from bench_actor import percentiles  # run as python bench/bench_shield.py: bench/ is on the path

from agents.policies import path
from agents.policies.baselines import OrcaShield
from agents.policies.policy import ActorPolicy
from contracts.observation import Observation, observe

COUNTS = (2, 8, 10)
"""Neighbours the shields consider (each observation holds that many, all present)."""


def observation(neighbours: int, rng: np.random.Generator) -> Observation:
    """One agent flying at 4 m/s with ``neighbours`` others within 20 m, moving at up to 4 m/s."""
    return observe(
        np.zeros((1, 2)),
        np.array([[4.0, 0.0]]),
        np.array([[80.0, 0.0]]),
        rng.uniform(-20.0, 20.0, (1, neighbours, 2)),
        rng.uniform(-4.0, 4.0, (1, neighbours, 2)),
        rng.uniform(0.0, 80.0, (1, neighbours)),
        np.ones((1, neighbours), dtype=bool),
        neighbours,
        50.0,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5000)
    args = parser.parse_args()
    actor = ActorPolicy(path("bundled:navigation"), 4.0)
    rng = np.random.default_rng(0)
    base_obs = observation(actor.neighbours, rng)
    base = percentiles(lambda: actor.wanted(base_obs), args.repeats)
    print(f"{'decision':<28} {'p50 us':>8} {'p90 us':>8} {'/ network':>10}")
    print(f"{'network alone (k = 2)':<28} {base[0]:>8.1f} {base[1]:>8.1f} {1.0:>10.2f}")
    for count in COUNTS:
        obs, shield = observation(count, rng), OrcaShield(neighbours=count)
        shield.filter(obs, actor.wanted(obs), 4.0)  # RVO2 and the ufuncs loaded before timing
        shielded = percentiles(lambda o=obs, s=shield: s.filter(o, actor.wanted(o), 4.0), args.repeats)
        name = f"behind the shield, {count} near"
        print(f"{name:<28} {shielded[0]:>8.1f} {shielded[1]:>8.1f} {shielded[0] / base[0]:>10.2f}")


if __name__ == "__main__":
    main()
