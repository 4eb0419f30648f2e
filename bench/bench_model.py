"""Batched model throughput: vehicle-steps per second at batch x vehicles = 1, 1,000, 100,000.

One vehicle-step is one internal step (``dt`` = 0.01 s) of one vehicle: velocity, attitude and
climb controllers plus the six-channel plant. References change every 10 steps (an agent's
0.1 s action). Baseline, measured in the same run: the same vehicles as separate batch-of-one
models stepped in a Python loop (what a non-batched simulator does), timed on up to 200 of them.
Each figure is the best of ``--repeats`` runs (the machine is shared and noisy).

    python bench/bench_model.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):  # as in the vehicle process
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from vehicles.dynamics.model import Multirotor  # noqa: E402

SHAPES = ((1, 1), (100, 10), (10_000, 10))
ACTION_STEPS = 10


def airborne(batch: tuple[int, ...]) -> Multirotor:
    m = Multirotor(batch=batch)
    pos = np.zeros(batch + (3,))
    pos[..., 2] = -20.0
    m.reset(position_ned=pos, airborne=True)
    return m


def batched_rate(batch: tuple[int, int], actions: int, rng: np.random.Generator) -> float:
    m = airborne(batch)
    refs = rng.uniform(-8.0, 8.0, size=(actions,) + batch + (3,))
    t0 = time.perf_counter()
    for a in range(actions):
        m.step(refs[a], steps=ACTION_STEPS)
    return batch[0] * batch[1] * actions * ACTION_STEPS / (time.perf_counter() - t0)


def looped_rate(count: int, actions: int, rng: np.random.Generator) -> float:
    models = [airborne((1, 1)) for _ in range(count)]
    refs = rng.uniform(-8.0, 8.0, size=(actions, count, 1, 1, 3))
    t0 = time.perf_counter()
    for a in range(actions):
        for i, m in enumerate(models):
            m.step(refs[a, i], steps=ACTION_STEPS)
    return count * actions * ACTION_STEPS / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'batch x vehicles':>18} {'vehicle-steps/s':>16} {'looped baseline':>16} {'ratio':>7}")
    for shape in SHAPES:
        n = shape[0] * shape[1]
        actions = max(2, min(200, 2_000_000 // (n * ACTION_STEPS)))
        fast = max(batched_rate(shape, actions, rng) for _ in range(args.repeats))
        base = max(
            looped_rate(min(n, 200), max(2, 2000 // min(n, 200) // ACTION_STEPS), rng) for _ in range(args.repeats)
        )
        print(f"{shape[0]:>9} x {shape[1]:<6} {fast:>16,.0f} {base:>16,.0f} {fast / base:>6.1f}x")


if __name__ == "__main__":
    main()
