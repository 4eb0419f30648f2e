"""Evaluation in the batched environment: cases of the task (random swarms here; the paper's
scenarios from ``harness.evaluation``) flown by a policy, as table rows.

``rollout`` flies E episodes of one case at once with any policy given as a function
``Observation -> (E*N, 2) m/s`` (what the agent process calls), so an exported actor is judged
exactly as it flies. Figures per episode follow ``harness.score``: success is every agent
within the goal radius at once; time to success and arrival spread are in simulated seconds;
smoothness is the mean change of the commanded velocity per decision, m/s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agents.env import EnvConfig, SwarmNavigation
from agents.task import succeeded
from contracts.observation import Observation

Act = Callable[[Observation, np.ndarray], np.ndarray]
"""(observation of E*N agents, (E*N,) maximum speeds) -> (E*N, 2) velocity references, m/s."""

RANDOM_AGENTS = (3, 6, 10, 50)
RANDOM_SPEEDS = (1.0, 4.0, 12.0)


@dataclass(frozen=True)
class Case:
    """One row of the table: E episodes of one swarm."""

    name: str
    env: EnvConfig
    starts: np.ndarray | None
    """(N, 2) fixed starts (jittered per episode), or None for random ones."""
    targets: np.ndarray | None
    payload_kg: np.ndarray | None = None
    jitter_m: float = 2.0
    """Fixed starts move by up to this (uniform, per axis) in every episode but the first."""


def random_case(agents: int, speed: float, episodes: int) -> Case:
    side = 100.0 * math.sqrt(agents / 3)
    env = EnvConfig(
        agents=agents,
        envs=episodes,
        size_m=(side, side),
        max_speed=speed,
        max_steps=step_limit(side * math.sqrt(2), speed),
    )
    return Case(f"random N={agents} @{speed:g} m/s", env, None, None)


def step_limit(distance_m: float, speed: float) -> int:
    """Decisions allowed: three times the straight flight at full speed, plus 30 s."""
    return int(math.ceil((3 * distance_m / speed + 30.0) / 0.1))


def rollout(case: Case, act: Act, seed: int = 0) -> dict:
    """Fly the case's episodes to their end; returns one table row."""
    c = case.env
    env = SwarmNavigation(c, seed=seed)
    rng = np.random.default_rng(seed)
    starts = targets = None
    if case.starts is not None and case.targets is not None:
        jitter = rng.uniform(-case.jitter_m, case.jitter_m, (c.envs, c.agents, 2))
        jitter[0] = 0.0
        starts = case.starts[None] + jitter
        targets = np.broadcast_to(case.targets, starts.shape)
    env.reset(starts=starts, targets=targets)
    if case.payload_kg is not None:
        env.model.set_payload(np.broadcast_to(case.payload_kg, (c.envs, c.agents)))
    return _fly(case, env, act)


def _fly(case: Case, env: SwarmNavigation, act: Act) -> dict:
    c = case.env
    e, n = c.envs, c.agents
    running = np.ones(e, dtype=bool)
    success_t = np.full(e, np.nan)
    arrival = np.full((e, n), np.nan)
    collided = np.zeros(e, dtype=bool)
    change_sum, change_count = np.zeros(e), np.zeros(e)
    last = None
    speeds = np.repeat(env.max_speed, n)
    for _ in range(c.max_steps):
        command = act(env.observation(), speeds).reshape(e, n, 2)
        if last is not None:
            change_sum += np.where(running, np.hypot(*(command - last).transpose(2, 0, 1)).mean(axis=1), 0.0)
            change_count += running
        last = command
        out = env.step(command)
        t = env.t * c.period_s
        arrival = np.where(running[:, None] & out.in_goal & np.isnan(arrival), t[:, None], arrival)
        done = running & out.in_goal.all(axis=1)
        success_t[done] = t[done]
        collided |= running & out.collided.any(axis=1)
        running &= ~(out.terminated | out.truncated)
        if not running.any():
            break
    ok = succeeded(~np.isnan(success_t), collided)
    arrived = ~np.isnan(arrival).any(axis=1)
    spread = np.where(arrived, np.max(np.nan_to_num(arrival), axis=1) - np.min(np.nan_to_num(arrival), axis=1), np.nan)
    return {
        "scenario": case.name,
        "agents": n,
        "episodes": e,
        "max_speed_mps": c.max_speed,
        "success_rate": float(ok.mean()),
        "mean_time_to_success_s": _mean(success_t[ok]),
        "arrival_spread_s": _mean(spread[ok]),
        "collision_rate": float(collided.mean()),
        "smoothness": _mean(change_sum / np.maximum(change_count, 1)),
    }


def _mean(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if len(x) else None


def policy_act(spec: str) -> Act:
    """The ``Act`` of a policy spec as ``agents.policy.load_policy`` reads it (the agent's path)."""
    from agents.policy import ActorPolicy, load_policy

    policy = load_policy(spec, 1.0)  # fails now on a bad spec

    def act(obs: Observation, speeds: np.ndarray) -> np.ndarray:
        if isinstance(policy, ActorPolicy):
            policy.max_speed = speeds
            return policy.act(obs)
        return load_policy(spec, speeds).act(obs)

    return act


def evaluate(act: Act, cases: list[Case], seed: int = 0, progress: Callable[[dict], None] | None = None) -> list[dict]:
    rows = []
    for case in cases:
        rows.append(rollout(case, act, seed))
        if progress is not None:
            progress(rows[-1])
    return rows


def format_table(rows: list[dict]) -> str:
    head = (
        f"{'scenario':<28} {'N':>3} {'eps':>4} {'success':>8} {'t_success s':>11} {'spread s':>8} "
        f"{'collide':>7} {'smooth':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['scenario']:<28} {r['agents']:>3} {r['episodes']:>4} {r['success_rate']:>8.0%} "
            f"{_fmt(r['mean_time_to_success_s']):>11} {_fmt(r['arrival_spread_s']):>8} "
            f"{r['collision_rate']:>7.0%} {_fmt(r['smoothness'], 3):>7}"
        )
    return "\n".join(lines)


def _fmt(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"
