"""Environment throughput: agent-steps per second of ``agents.learning.env.SwarmNavigation`` beside VMAS's
``navigation`` scenario, same agents (3) and environments, in one run.

One agent-step is one agent's 0.1 s decision. Ours steps the identified multirotor under its
controllers 10 internal steps per decision; VMAS steps its point-mass physics (its defaults for
the scenario, torch on the CPU). Random actions; best of ``--repeats``, the two interleaved (one
of ours, one of VMAS, again) so that both see the same phases of a shared machine. The ratio is
ours / VMAS.

    python bench/bench_env.py [--batches 1 64 1024 8192] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agents.learning.env import EnvConfig, SwarmNavigation

AGENTS = 3


def ours(envs: int, steps: int) -> float:
    env = SwarmNavigation(EnvConfig(agents=AGENTS, envs=envs, max_speed=4.0, max_steps=10**9), seed=0)
    env.reset()
    actions = np.random.default_rng(0).uniform(-4, 4, (8, envs, AGENTS, 2))
    env.step(actions[0])
    t0 = time.perf_counter()
    for k in range(steps):
        env.step(actions[k % 8])
    return envs * AGENTS * steps / (time.perf_counter() - t0)


def vmas_rate(envs: int, steps: int) -> float | None:
    try:
        import torch
        import vmas
    except ImportError:
        return None
    torch.set_num_threads(2)
    env = vmas.make_env("navigation", num_envs=envs, device="cpu", continuous_actions=True, n_agents=AGENTS, seed=0)
    env.reset()
    actions = [torch.rand(envs, 2) * 2 - 1 for _ in range(AGENTS)]
    env.step(actions)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    return envs * AGENTS * steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 8192])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    print(f"{'envs':>6} {'ours agent-steps/s':>19} {'VMAS agent-steps/s':>19} {'ratio':>7}")
    for e in args.batches:
        steps = max(20, min(300, 100_000 // e))  # the same steps for both, at least 20
        # interleaved, ours then VMAS in each repeat, so that both see the same phases of a
        # shared machine (its speed moves by up to 2x over minutes); best of the repeats each
        mine, theirs = 0.0, []
        for _ in range(args.repeats):
            mine = max(mine, ours(e, steps))
            theirs.append(vmas_rate(e, steps))
        best = None if theirs[0] is None else max(t for t in theirs if t is not None)
        ratio = "-" if best is None else f"{mine / best:.2f}x"
        print(
            f"{e:>6} {mine:>19,.0f} {('not installed' if best is None else f'{best:,.0f}'):>19} {ratio:>7}", flush=True
        )


if __name__ == "__main__":
    main()
