"""Evaluation in the batched environment: cases of the task (random swarms here; the paper's
scenarios from ``harness.scenarios.evaluation``) flown by a policy, as table rows.

``rollout`` flies E episodes of one case at once with any policy given as a function
``Observation -> (E*N, 2) m/s`` (what the agent process calls), so an exported actor is judged
exactly as it flies. Figures per episode follow ``harness.run.score``: success is every agent
within the goal radius at once; time to success and arrival spread are in simulated seconds;
smoothness is the mean change of the commanded velocity per decision, m/s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numba
import numpy as np

from agents.learning import stats
from agents.learning.env import CONFLICT_RADIUS_M, EnvConfig, SwarmNavigation
from agents.learning.task import succeeded
from agents.policies.baselines import within_speed
from contracts.observation import Observation

if TYPE_CHECKING:
    from agents.policies.policy import ActorPolicy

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


CONFLICT_AGENTS = (6, 10, 16, 20, 24)
CONFLICT_SPEED = 4.0
CONFLICT_SIDE_M = 100.0
"""The area of a conflict row: the largest circle (``agents.learning.env.CONFLICT_RADIUS_M``) fits."""


def conflict_case(agents: int, speed: float, episodes: int) -> Case:
    """Symmetric conflicts (``EnvConfig.conflict_fraction``): every straight path meets at one
    point at the same time."""
    env = EnvConfig(
        agents=agents,
        envs=episodes,
        size_m=(CONFLICT_SIDE_M, CONFLICT_SIDE_M),
        max_speed=speed,
        conflict_fraction=1.0,
        max_steps=step_limit(2 * CONFLICT_RADIUS_M[1], speed),
    )
    return Case(f"conflict N={agents} @{speed:g} m/s", env, None, None)


def step_limit(distance_m: float, speed: float) -> int:
    """Decisions allowed: three times the straight flight at full speed, plus 30 s."""
    return int(math.ceil((3 * distance_m / speed + 30.0) / 0.1))


def rollout(case: Case, act: Act, seed: int = 0, end_on_collision: bool = False, slots: int | None = None) -> dict:
    """Fly the case's episodes to their end; returns one table row (``row``'s fields).

    An episode ends when the swarm is in its goal at once, or at the case's step limit. A
    collision fails it but does not end it, so that every collision of the flight is counted;
    ``end_on_collision`` ends it there instead (the same success rate, sooner: training's
    evaluations). ``slots``: the neighbour slots ``act`` is observed with, nearest first (an
    actor's shield may consider more than the case's k, ``ActorAct.slots``); None: the k."""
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
    return row(case, _fly(c, env, act, end_on_collision, c.neighbours if slots is None else slots))


@dataclass
class Flights:
    """What E episodes of N agents did, per episode (E,) unless said."""

    success_t: np.ndarray
    """Simulated s when the swarm was first in its goal at once; NaN if never."""
    arrival: np.ndarray
    """(E, N) s when each agent first reached its goal; NaN if never."""
    collided: np.ndarray
    """bool: some pair came closer than the collision distance."""
    collisions: np.ndarray
    """Collision events: a pair coming closer than the collision distance (again)."""
    nearest_m: np.ndarray
    """The smallest distance between two agents' centres (3-D) in the episode, m."""
    flown_s: np.ndarray
    """The episode's length, simulated s."""
    smoothness: np.ndarray
    """The mean change of the commanded velocity per decision, m/s."""


def _fly(c: EnvConfig, env: SwarmNavigation, act: Act, end_on_collision: bool, slots: int) -> Flights:
    e, n = c.envs, c.agents
    running = np.ones(e, dtype=bool)
    f = Flights(
        np.full(e, np.nan), np.full((e, n), np.nan), np.zeros(e, dtype=bool), np.zeros(e, dtype=np.int64),
        np.full(e, np.inf), np.zeros(e), np.zeros(e),
    )  # fmt: skip
    change_count = np.zeros(e)
    close = np.zeros((e, n, n), dtype=bool)
    last = np.zeros((e, n, 2))
    speeds = np.repeat(env.max_speed, n)
    for step in range(c.max_steps):
        command = _act_running(act, env.observation(slots), speeds, running, n)
        if step:
            f.smoothness += np.where(running, np.hypot(*(command - last).transpose(2, 0, 1)).mean(axis=1), 0.0)
            change_count += running
        last = command
        out = env.step(command)
        _separation(env.model.position_ned, running, c.collision_m, close, f.nearest_m, f.collisions)
        t = env.t * c.period_s
        f.arrival = np.where(running[:, None] & out.in_goal & np.isnan(f.arrival), t[:, None], f.arrival)
        done = running & out.in_goal.all(axis=1)
        f.success_t[done & np.isnan(f.success_t)] = t[done & np.isnan(f.success_t)]
        f.collided |= running & out.collided.any(axis=1)
        f.flown_s[running] = t[running]
        running &= ~(done | (f.collided & end_on_collision))
        if not running.any():
            break
    f.smoothness /= np.maximum(change_count, 1)
    return f


def _act_running(act: Act, obs: Observation, speeds: np.ndarray, running: np.ndarray, n: int) -> np.ndarray:
    """(E, N, 2) the commands of the running episodes' agents; zeros in the episodes that ended
    (a policy decides for each agent alone, so who else is in the batch changes nothing)."""
    rows = np.repeat(running, n)
    command = np.zeros((len(rows), 2))
    if rows.all():
        command[:] = act(obs, speeds)
    else:
        taken = Observation(*(np.asarray(getattr(obs, f.name))[rows] for f in fields(Observation)))
        command[rows] = act(taken, speeds[rows])
    return command.reshape(-1, n, 2)


@numba.njit(cache=True)
def _separation(
    position: np.ndarray,
    running: np.ndarray,
    collision_m: float,
    close: np.ndarray,
    nearest: np.ndarray,
    events: np.ndarray,
) -> None:
    """For the running episodes: the nearest pair so far (``nearest`` (E,), m) and the collision
    events (``events`` (E,)): pairs of ``position`` (E, N, 3) closer than ``collision_m`` that
    were not the step before (``close`` (E, N, N), updated)."""
    for e in range(position.shape[0]):
        if not running[e]:
            continue
        for i in range(position.shape[1]):
            for j in range(i + 1, position.shape[1]):
                dx = position[e, i, 0] - position[e, j, 0]
                dy = position[e, i, 1] - position[e, j, 1]
                dz = position[e, i, 2] - position[e, j, 2]
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                nearest[e] = min(nearest[e], d)
                now = d < collision_m
                if now and not close[e, i, j]:
                    events[e] += 1
                close[e, i, j] = now


def row(case: Case, f: Flights) -> dict:
    """One table row: each figure with its 95 % interval (``*_ci``: [low, high]; Wilson for the
    rates, exact Poisson for collisions per agent-hour, Student's t for the means over the
    episodes they concern: times and spreads over the successful ones)."""
    e, n = f.arrival.shape
    ok = succeeded(~np.isnan(f.success_t), f.collided)
    spread = np.ptp(f.arrival[ok], axis=1)  # a success means every agent arrived
    agent_hours = float(n * f.flown_s.sum() / 3600.0)
    per_hour = stats.poisson_rate(int(f.collisions.sum()), agent_hours) if agent_hours > 0 else (math.nan,) * 3
    out = {
        "scenario": case.name,
        "agents": n,
        "episodes": e,
        "max_speed_mps": case.env.max_speed,
        "success_rate": float(ok.mean()),
        "success_ci": list(stats.wilson(int(ok.sum()), e)),
        "collision_rate": float(f.collided.mean()),
        "collision_ci": list(stats.wilson(int(f.collided.sum()), e)),
        "collisions": int(f.collisions.sum()),
        "agent_hours": agent_hours,
        "collisions_per_agent_hour": per_hour[0],
        "collisions_per_agent_hour_ci": list(per_hour[1:]),
        "worst_separation_m": float(f.nearest_m.min()) if n > 1 else None,
    }
    for key, values in (
        ("mean_time_to_success_s", f.success_t[ok]),
        ("arrival_spread_s", spread),
        ("min_separation_m", f.nearest_m if n > 1 else np.array([])),
        ("smoothness", f.smoothness),
    ):
        estimate = stats.mean_interval(values)
        out[key] = None if estimate is None else estimate[0]
        out[key.removesuffix("_s").removesuffix("_m") + "_ci"] = None if estimate is None else list(estimate[1:])
    return out


def policy_act(spec: str, shield: bool = True) -> Act:
    """The ``Act`` of a policy spec as ``agents.policies.policy.load_policy`` reads it (the agent's
    path): an ``ActorAct`` for an exported actor (``shield=False``: without its shield)."""
    from agents.policies.policy import ActorPolicy, load_policy

    policy = load_policy(spec, 1.0)  # fails now on a bad spec
    if isinstance(policy, ActorPolicy):
        return ActorAct(policy, shield)

    def act(obs: Observation, speeds: np.ndarray) -> np.ndarray:
        return load_policy(spec, speeds).act(obs)

    return act


BARE = " (no shield)"
"""Added to a shielded actor's name for its network flown alone (``with_bare_networks``)."""


def with_bare_networks(acts: dict[str, Act]) -> dict[str, Act]:
    """``acts`` with, after each shielded ``ActorAct``, the same network without its shield
    (named with ``BARE``): how much of its safety is the network's own."""
    out: dict[str, Act] = {}
    for name, act in acts.items():
        out[name] = act
        if isinstance(act, ActorAct) and act.shielded:
            out[name + BARE] = ActorAct(act.policy, shield=False)
    return out


SHIELD_CHANGE_MPS = 0.1
"""A decision the shield changed by more than this counts as changed (``ActorAct``)."""


class ActorAct:
    """An exported actor as the agents fly it (an ``Act``): behind its shield, or without it
    (``shield=False``: the network's own velocities). Behind it, it counts the decisions flown
    since ``start``, those the shield changed by more than ``SHIELD_CHANGE_MPS`` and the sum of
    the changes (``shield_figures``). A change is measured from the network's velocity within
    the maximum speed: the environment (and the agent's limits) would cap it anyway."""

    def __init__(self, policy: ActorPolicy, shield: bool = True) -> None:
        self.policy = policy
        self.shielded = shield and policy.shield is not None
        self.start()

    def start(self) -> None:
        self.decisions, self.changed, self.change_sum_mps = 0, 0, 0.0

    @property
    def slots(self) -> int:
        """The neighbour slots it is observed with, whatever a case's agents observe: its ``view``
        behind its shield (``ActorPolicy.view``), its network's k without it. An actor file says
        how many neighbours its network reads, so each actor flies the episodes with its own k."""
        return self.policy.view if self.shielded else self.policy.neighbours

    def __call__(self, obs: Observation, speeds: np.ndarray) -> np.ndarray:
        self.policy.max_speed = speeds
        if not self.shielded:
            return self.policy.wanted(obs)
        wanted, flown = self.policy.decide(obs)
        change = np.hypot(*(flown - within_speed(wanted, speeds)).T)  # not the speed limit, which binds anyway
        self.decisions += len(change)
        self.changed += int(np.count_nonzero(change > SHIELD_CHANGE_MPS))
        self.change_sum_mps += float(change.sum())
        return flown

    def shield_figures(self) -> dict:
        """What the shield did since ``start``: ``shield`` (``on``, or ``off`` flown without it),
        the share of decisions it changed and their mean change, m/s (None without it)."""
        if not self.shielded:
            return {"shield": "off", "shield_changed": None, "shield_mean_change_mps": None}
        d = max(self.decisions, 1)
        return {"shield": "on", "shield_changed": self.changed / d, "shield_mean_change_mps": self.change_sum_mps / d}


@dataclass(frozen=True)
class Split:
    """A set of cases and the seed of their episodes (``harness.scenarios.evaluation``: the test split;
    ``agents.learning.train_config``: the validation split)."""

    name: str
    cases: tuple[Case, ...]
    seed: int


def evaluate(acts: dict[str, Act], split: Split, progress: Callable[[dict], None] | None = None) -> list[dict]:
    """Every case of ``split`` flown by every policy of ``acts`` (name -> ``Act``), the same
    episodes for each: rows case by case, the policies side by side (each row's ``policy``; an
    ``ActorAct``'s rows add its ``shield_figures``)."""
    rows = []
    for case in split.cases:
        for name, act in acts.items():
            slots, figures = None, {}
            if isinstance(act, ActorAct):
                act.start()
                slots = act.slots
            result = rollout(case, act, split.seed, slots=slots)
            if isinstance(act, ActorAct):
                figures = act.shield_figures()
            rows.append({"policy": name, "split": split.name, **result, **figures})
            if progress is not None:
                progress(rows[-1])
    return rows


POLICY_WIDTH = 30
"""The policy column's least width; a longer name widens it for the whole table."""


def table_head(policy_width: int = POLICY_WIDTH) -> str:
    """The table's header line, its policy column ``policy_width`` wide."""
    return (
        f"{'scenario':<22} {'policy':<{policy_width}} {'N':>3} {'eps':>4} {'success':>15} {'collide':>15} "
        f"{'per agent-h':>17} {'t_success s':>13} {'spread s':>12} {'min sep m':>12} {'smooth':>6} {'shield':>11}"
    )


def format_table(rows: list[dict], policy_width: int | None = None) -> str:
    """Rows as a text table: rates with their 95 % intervals in brackets, means +- the half-width of
    theirs; min sep is the mean of the episodes' nearest approaches (the worst in brackets); shield
    is the share of decisions a shield changed by more than ``SHIELD_CHANGE_MPS`` and their mean
    change, m/s. The policy column is ``policy_width`` wide, by default as wide as the longest name."""
    width = policy_width or max([POLICY_WIDTH, *(len(r.get("policy", "-")) for r in rows)])
    head = table_head(width)
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['scenario']:<22} {r.get('policy', '-'):<{width}} {r['agents']:>3} {r['episodes']:>4} "
            f"{_rate(r['success_rate'], r['success_ci']):>15} {_rate(r['collision_rate'], r['collision_ci']):>15} "
            f"{_per_hour(r):>17} {_mean_text(r, 'mean_time_to_success_s', 'mean_time_to_success_ci'):>13} "
            f"{_mean_text(r, 'arrival_spread_s', 'arrival_spread_ci'):>12} {_separation_text(r):>12} "
            f"{_fmt(r['smoothness'], 3):>6} {_shield_text(r):>11}"
        )
    return "\n".join(lines)


def _shield_text(r: dict) -> str:
    if r.get("shield_changed") is None:
        return r.get("shield", "-")
    return f"{100 * r['shield_changed']:.0f}% {r['shield_mean_change_mps']:.2f}"


def _rate(value: float, ci: list[float]) -> str:
    return f"{100 * value:.0f}% [{100 * ci[0]:.0f},{100 * ci[1]:.0f}]"


def _per_hour(r: dict) -> str:
    lo, hi = r["collisions_per_agent_hour_ci"]
    return f"{r['collisions_per_agent_hour']:.1f} [{lo:.1f},{hi:.1f}]"


def _mean_text(r: dict, key: str, ci: str) -> str:
    if r[key] is None:
        return "-"
    return f"{r[key]:.1f}+-{(r[ci][1] - r[ci][0]) / 2:.1f}"


def _separation_text(r: dict) -> str:
    if r["min_separation_m"] is None:
        return "-"
    return f"{r['min_separation_m']:.1f} ({r['worst_separation_m']:.1f})"


def _fmt(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"
