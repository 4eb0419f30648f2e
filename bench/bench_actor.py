"""Actor decision time: the fixed-order compiled forward pass (``agents.policies.mlp``, the same bits on
every CPU) against the numpy actor it replaced (``np.tanh(x @ w + b)`` through OpenBLAS), both
on the bundled policy, measured in the same run.

    python bench/bench_actor.py [--repeats 20000]

Prints p50 and p90 in microseconds per call at batch 1 (one agent per process) and batch 50 (a
process serving 50 agents with ``--group``), and the ratio numpy / fixed-order (> 1: faster).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agents.policies import path
from agents.policies.policy import ActorPolicy


def numpy_forward(x: np.ndarray, weights: tuple[np.ndarray, ...], biases: tuple[np.ndarray, ...]) -> np.ndarray:
    """The actor as first written: float32 matmuls through BLAS, numpy's tanh (CPU-dependent bits)."""
    h = x.astype(np.float32)
    for w, b in zip(weights[:-1], biases[:-1]):
        h = np.maximum(h @ w + b, 0.0)
    return np.tanh(h @ weights[-1] + biases[-1])


def percentiles(call, repeats: int) -> tuple[float, float]:
    times = np.empty(repeats)
    for i in range(repeats):
        t = time.perf_counter()
        call()
        times[i] = time.perf_counter() - t
    return float(np.percentile(times, 50) * 1e6), float(np.percentile(times, 90) * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20000)
    args = parser.parse_args()
    actor = ActorPolicy(path("bundled:navigation"), 4.0)
    rng = np.random.default_rng(0)
    print(f"{'batch':>5}  {'fixed p50':>9}  {'fixed p90':>9}  {'numpy p50':>9}  {'numpy p90':>9}  numpy/fixed")
    for batch in (1, 50):
        x = rng.uniform(-1, 1, size=(batch, actor.weights[0].shape[0]))
        fixed = percentiles(lambda x=x: actor.forward(x), args.repeats)
        base = percentiles(lambda x=x: numpy_forward(x, actor.weights, actor.biases), args.repeats)
        print(
            f"{batch:>5}  {fixed[0]:>9.2f}  {fixed[1]:>9.2f}  {base[0]:>9.2f}  {base[1]:>9.2f}  "
            f"{base[0] / fixed[0]:>10.2f}"
        )


if __name__ == "__main__":
    main()
