"""``swarm imitate``: an actor that learns to fly as a demonstrator does (DAgger).

The demonstrator is a policy of the agents' protocol, paced ORCA by default
(``builtin:paced-orca``: pace's arrival together, ORCA's avoidance). It sees what the actor sees,
the agent's own observation (the paced layout, with each neighbour's pace), so the actor can
learn the same decisions. By default the actor flies behind ORCA's shield
(``agents.policies.baselines.OrcaShield``), in the rounds, in validation and in its exported file: the
shield catches what the imitation gets wrong.
Read ``Imitation.run`` top to bottom. Each round:

1. it flies E random swarms of one size (the sizes in turn, the episodes' maximum speeds drawn
   from ``speed_range``);
2. at every ``record_every``-th decision it labels every agent's observation with the
   demonstrator's action (DAgger: Ross, Gordon and Bagnell, 2011). Who flies is the
   demonstrator with probability ``beta`` per decision, else the actor itself, so that later
   rounds gather the states the actor's own mistakes lead to;
3. it fits the actor to all labels so far (mean squared error of the normalized velocities);
4. it flies the validation split (training's checkpoint picks, ``agents.learning.train_config``) and keeps
   the actor whose worst validation success is the best so far.

The episodes draw from ``seed``'s generators, and the validation split from its own seed. The
test split of ``swarm eval`` (``harness.scenarios.evaluation.TEST_SEED``) is never flown here. Outputs in
``<out_dir>/<name>/``: ``metrics.csv``, ``checkpoint.pt`` (each round: ``--resume`` goes on from
it), ``best.npz`` and ``policy.npz`` (the best actor), whose spec records the config, the
provenance and the validation figures it was picked on.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents import policies
from agents.learning.env import EnvConfig, SwarmNavigation
from agents.learning.evaluate import Act, policy_act, random_case, rollout
from agents.learning.export import OFFSET_SCALE_M, export_actor
from agents.learning.networks import Actor
from agents.learning.train_config import VALIDATION_CASES, VALIDATION_SEED
from agents.learning.train_log import MetricsLog, provenance
from agents.policies.baselines import SHIELD_NEIGHBOURS, OrcaShield, paced_velocity, preferred_velocity
from contracts.errors import ConfigError
from contracts.observation import NEAR_M, Observation, observation_layout, observation_vector

UNOBSTRUCTED: dict[str, Callable[[Observation, np.ndarray], np.ndarray]] = {
    policies.PACE: paced_velocity,
    policies.PACED_ORCA: paced_velocity,
}
"""What a demonstrator flies when no neighbour is near, (observation, (B,) maximum speeds) -> (B, 2)
m/s; any other demonstrator: straight at the target (``agents.policies.baselines.preferred_velocity``)."""


@dataclass(frozen=True)
class ImitationConfig:
    """Everything an imitation run depends on (``swarm imitate CONFIG.toml`` sets any of these)."""

    name: str = "imitation"
    """Run name: the output folder is ``<out_dir>/<name>``."""
    out_dir: str = "runs/imitate"
    seed: int = 1
    """Seeds torch, numpy and the episodes."""
    demonstrator: str = "builtin:paced-orca"
    """The policy imitated (any spec ``swarm eval`` takes)."""
    sizes: tuple[int, ...] = (3, 6, 10, 20, 50, 50)
    """Swarm sizes, one per round in turn; each flies in a square of ``100 * sqrt(N / 3)`` m, as
    ``swarm eval``'s random swarms do. 50 twice: dense encounters are what the actor learns last."""
    agent_episodes: int = 160
    """Agents flown at once per round: E = agent_episodes // N swarms (at least 2)."""
    speed_range: tuple[float, float] = (1.0, 12.0)
    """Each episode's maximum speed, drawn log-uniformly, m/s."""
    crossing_fraction: float = 0.5
    """Share of episodes whose paths all cross at one point (swarms of up to 6: more do not fit)."""
    conflict_fraction: float = 0.0
    """Share of episodes that are symmetric conflicts (``agents.learning.env.EnvConfig.conflict_fraction``:
    every path through one point at the same time), at every size (after the crossing and packed
    ones)."""
    packed_fraction: float = 0.3
    """Share of episodes whose targets (and in half of them the starts) form a tight grid, as the
    paper's line_10 and swarm_50 do (``agents.learning.env.EnvConfig.packed_fraction``). Without them the
    actor stopped short of goals between neighbours standing in theirs: line_10 31 %, swarm_50
    39 % (docs/results.md)."""
    rounds: int = 18
    episode_steps: int = 400
    """Decisions per round; episodes that end (arrival, collision, this limit) start again."""
    record_every: int = 2
    """Label every this many decisions (neighbouring decisions are nearly the same sample)."""
    beta_decay: float = 0.5
    """The demonstrator flies a decision with probability ``beta_decay ** round`` (1 in round 0)."""
    epochs: int = 3
    """Passes over all labels per round."""
    avoidance_weight: float = 10.0
    """Each label's weight in the loss is 1 + this times how far (normalized) the demonstrator's
    velocity is from the one it flies when no one is near (``UNOBSTRUCTED``): the rare decisions
    that avoid someone count more than the many that fly on."""
    arrival_weight: float = 10.0
    """Labels within ``NEAR_M`` of the agent's target weigh up to 1 + this (linearly, the most at
    the target): the few decisions that settle an agent in its goal decide the episode. Without
    them the actor stopped 2-5 m short of its goal at 12 m/s, where the right speed is a small
    share of the maximum: random N=3 at 12 m/s 73 %, N=6 51 % (docs/results.md)."""
    batch_size: int = 512
    lr: float = 1e-3
    hidden: int = 128
    """The actor: 4 ReLU layers of this width (the paper's 64 imitated ORCA less well: random
    N=50 at 4 m/s 44 % against 69 %, docs/results.md), tanh outputs."""
    neighbours: int = 2
    observation_range_m: float = 50.0
    paced_observation: bool = True
    """The actor observes the paced layout (``contracts.observation.PACE_FEATURE`` per neighbour
    slot: how much farther the neighbour has to go), which a demonstrator that paces
    (``builtin:paced-orca``) decides on and the plain layout does not show."""
    shield: bool = True
    """Fly, pick and export the actor behind ORCA (``agents.policies.baselines.OrcaShield``): its velocities
    are made collision-free against the neighbours it hears (``shield_neighbours``). DAgger then
    gathers the states the shielded actor reaches, and the validation picks the shielded actor."""
    shield_neighbours: int = SHIELD_NEIGHBOURS
    """The most neighbours the shield considers, nearest first: all an agent hears by default; the
    shield of the actor files before version 4 considered the ``neighbours`` its network observes."""
    demonstrator_neighbours: int | None = None
    """The neighbours the demonstrator observes, nearest first; None: the actor's ``neighbours``.
    More makes a privileged teacher: it avoids neighbours the actor does not observe, and the
    actor learns what to do from what it does observe."""
    validation_episodes: int = 16
    """Episodes of each validation case per round."""
    threads: int = 1

    def __post_init__(self) -> None:
        if not self.sizes or min(self.sizes) < 1 or self.rounds < 1 or self.episode_steps < 1:
            raise ConfigError("sizes must be >= 1, rounds and episode_steps >= 1")
        if not 0 < self.beta_decay <= 1 or self.record_every < 1 or self.epochs < 1:
            raise ConfigError("beta_decay must be in (0, 1], record_every and epochs >= 1")
        shares = (self.crossing_fraction, self.packed_fraction, self.conflict_fraction)
        if min(shares) < 0 or sum(shares) > 1:
            raise ConfigError("crossing, packed and conflict fractions must be >= 0, together at most 1")

    @classmethod
    def from_toml(cls, path: Path, **overrides: Any) -> ImitationConfig:
        import tomllib

        data: dict[str, Any] = tomllib.loads(path.read_text())
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise ConfigError(f"{path}: unknown imitation options {sorted(unknown)}")
        data = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return replace(cls(**data), **overrides)


class Imitation:
    """One imitation run: ``run()`` returns the policy file."""

    def __init__(self, config: ImitationConfig, resume: bool = False) -> None:
        c = self.c = config
        self.out = Path(c.out_dir) / c.name
        self.out.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(c.threads)
        random.seed(c.seed)
        torch.manual_seed(c.seed)
        self.rng = np.random.default_rng(c.seed)
        self.demonstrator = policy_act(c.demonstrator)
        self.unobstructed = UNOBSTRUCTED.get(c.demonstrator, preferred_velocity)
        self.shield = OrcaShield(neighbours=c.shield_neighbours) if c.shield else None
        self.teacher_slots = c.neighbours if c.demonstrator_neighbours is None else c.demonstrator_neighbours
        self.view = max(c.neighbours, self.teacher_slots, self.shield.neighbours if self.shield else 0)
        """The neighbour slots observed: the most that the network, the demonstrator or the shield reads."""
        dim = _obs_dim(c)
        self.actor = Actor(dim, c.hidden)
        self.opt = torch.optim.Adam(self.actor.parameters(), lr=c.lr)
        self.inputs, self.labels = np.zeros((0, dim), np.float32), np.zeros((0, 2), np.float32)
        self.weights = np.zeros(0, np.float32)
        self.history: list[dict] = []
        self.round, self.best, self.transitions = 0, -1.0, 0
        """Rounds done, the best worst validation success, swarm transitions flown (steps x E)."""
        self.provenance = provenance()
        self.log = MetricsLog(self.out)
        if resume:
            self._load()

    def run(self) -> Path:
        c = self.c
        while self.round < c.rounds:
            n = c.sizes[self.round % len(c.sizes)]
            inputs, labels, weights = self._fly(n, beta=c.beta_decay**self.round)
            self.inputs = np.concatenate([self.inputs, inputs])
            self.labels = np.concatenate([self.labels, labels])
            self.weights = np.concatenate([self.weights, weights])
            loss = self._fit()
            self.transitions += c.episode_steps * self._envs(n)
            row = {
                "charts/transitions": self.transitions,
                "charts/round": self.round,
                "charts/agents": n,
                "charts/labels": len(self.labels),
                "loss/mse": loss,
            }
            row.update(self._validate())
            self.history.append(row)
            self.log.write(self.history)
            if row["val/worst"] >= self.best:  # ties: the later actor, which has seen more
                self.best = row["val/worst"]
                self._export(self.out / "best.npz", row)
            self.round += 1
            self._save()
            print(f"round {row['charts/round']} N={n}: {len(self.labels)} labels, mse {loss:.4f}, " + _val_text(row))
        self.log.close()
        policy = self.out / "policy.npz"
        policy.write_bytes((self.out / "best.npz").read_bytes())
        return policy

    # ------------------------------------------------------------------ one round
    def _fly(self, n: int, beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fly E swarms of ``n`` for ``episode_steps`` decisions; the labelled observations, their
        labels and their weights."""
        c = self.c
        envs = self._envs(n)
        env = SwarmNavigation(self._env_config(n, envs), seed=c.seed * 100_003 + self.round)
        env.reset()
        inputs, labels, weights = [], [], []
        for step in range(c.episode_steps):
            obs, speeds = env.observation(self.view), np.repeat(env.max_speed, n)
            vectors = self._vectors(obs, speeds)
            taught = obs.nearest(self.teacher_slots)
            wanted = self.demonstrator(taught, speeds) / speeds[:, None]
            if step % c.record_every == 0:
                inputs.append(vectors.astype(np.float32))
                labels.append(wanted.astype(np.float32))
                weights.append(self._weights(taught, speeds, wanted).astype(np.float32))
            flown = wanted if self.rng.random() < beta else self._learner(obs, vectors, speeds)
            out = env.step((flown * speeds[:, None]).reshape(envs, n, 2))
            done = out.terminated | out.truncated
            if done.any():
                env.reset(mask=done)
        return np.concatenate(inputs), np.concatenate(labels), np.concatenate(weights)

    def _weights(self, obs: Observation, speeds: np.ndarray, wanted: np.ndarray) -> np.ndarray:
        """(B,) each label's weight in the loss (``avoidance_weight``, ``arrival_weight``)."""
        c = self.c
        avoided = np.hypot(*(wanted - self.unobstructed(obs, speeds) / speeds[:, None]).T)
        near = np.maximum(0.0, 1.0 - obs.remaining / NEAR_M)
        return 1.0 + c.avoidance_weight * avoided + c.arrival_weight * near

    def _envs(self, n: int) -> int:
        """E, the swarms of ``n`` flown at once in a round."""
        return max(2, self.c.agent_episodes // n)

    def _env_config(self, n: int, envs: int) -> EnvConfig:
        c = self.c
        side = 100.0 * math.sqrt(n / 3)
        crossing = c.crossing_fraction if n <= 6 else 0.0
        return EnvConfig(
            agents=n,
            envs=envs,
            size_m=(side, side),
            speed_range=c.speed_range,
            crossing_fraction=crossing,
            packed_fraction=c.packed_fraction,
            conflict_fraction=c.conflict_fraction,
            max_steps=c.episode_steps,
            neighbours=c.neighbours,
            observation_range_m=c.observation_range_m,
        )

    def _fit(self) -> float:
        """``epochs`` passes of Adam over every label so far; the last batch's loss."""
        x, y, w = torch.as_tensor(self.inputs), torch.as_tensor(self.labels), torch.as_tensor(self.weights)
        loss = torch.zeros(())
        for _ in range(self.c.epochs):
            order = torch.randperm(len(x))
            for start in range(0, len(x), self.c.batch_size):
                batch = order[start : start + self.c.batch_size]
                squared = torch.sum((self.actor(x[batch]) - y[batch]) ** 2, dim=1)
                loss = torch.sum(w[batch] * squared) / torch.sum(w[batch]) / 2
                self.opt.zero_grad()
                loss.backward()
                self.opt.step()
        return float(loss.detach())

    def _validate(self) -> dict[str, float]:
        row = {}
        for agents, speed in VALIDATION_CASES:
            case = random_case(agents, speed, self.c.validation_episodes)
            result = rollout(case, self._as_act(), VALIDATION_SEED, end_on_collision=True, slots=self.view)
            row[f"val/random_{agents}_{speed:g}mps"] = result["success_rate"]
        row["val/worst"] = min(row.values())
        return row

    # ------------------------------------------------------------------ the actor
    def _vectors(self, obs: Observation, speeds: np.ndarray) -> np.ndarray:
        """(B, D) the network's input from an observation of ``view`` slots (its nearest k)."""
        return observation_vector(obs.nearest(self.c.neighbours), speeds, OFFSET_SCALE_M, self.c.paced_observation)

    @torch.no_grad()
    def _act(self, vectors: np.ndarray) -> np.ndarray:
        """(B, D) observation vectors -> (B, 2) normalized actions."""
        return self.actor(torch.as_tensor(vectors, dtype=torch.float32)).numpy().astype(np.float64)

    def _learner(self, obs: Observation, vectors: np.ndarray, speeds: np.ndarray) -> np.ndarray:
        """(B, 2) the normalized actions the actor flies, behind its shield if it has one."""
        if self.shield is None:
            return self._act(vectors)
        return self.shield.filter(obs, self._act(vectors) * speeds[:, None], speeds) / speeds[:, None]

    def _as_act(self) -> Act:
        """The actor as ``agents.policies.policy.ActorPolicy`` flies it: velocities, behind its shield
        (from observations of ``view`` slots)."""

        def act(obs: Observation, speeds: np.ndarray) -> np.ndarray:
            wanted = self._act(self._vectors(obs, speeds)) * speeds[:, None]
            return wanted if self.shield is None else self.shield.filter(obs, wanted, speeds)

        return act

    def _export(self, path: Path, row: dict) -> None:
        trained = {**asdict(self.c), "method": "dagger", "result": row, "provenance": self.provenance}
        c = self.c
        export_actor(self.actor, path, c.neighbours, trained, shield=self.shield, paced=c.paced_observation)

    # ------------------------------------------------------------------ checkpoints
    def _save(self) -> None:
        state = {
            "actor": self.actor.state_dict(),
            "opt": self.opt.state_dict(),
            "round": self.round,
            "best": self.best,
            "transitions": self.transitions,
            "history": self.history,
            "inputs": torch.as_tensor(self.inputs),
            "labels": torch.as_tensor(self.labels),
            "weights": torch.as_tensor(self.weights),
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
        }
        tmp = self.out / "checkpoint.tmp.pt"
        torch.save(state, tmp)
        tmp.replace(self.out / "checkpoint.pt")

    def _load(self) -> None:
        path = self.out / "checkpoint.pt"
        if not path.exists():
            raise ConfigError(f"nothing to resume: no {path}")
        state = torch.load(path, weights_only=False)
        self.actor.load_state_dict(state["actor"])
        self.opt.load_state_dict(state["opt"])
        self.round, self.best, self.history = state["round"], state["best"], state["history"]
        self.transitions = state["transitions"]
        self.inputs, self.labels = state["inputs"].numpy(), state["labels"].numpy()
        self.weights = state["weights"].numpy()
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])


def _obs_dim(c: ImitationConfig) -> int:
    return len(observation_layout(c.neighbours, c.paced_observation))


def _val_text(row: dict) -> str:
    return "validation " + " ".join(f"{k.removeprefix('val/')} {v:.0%}" for k, v in row.items() if k.startswith("val/"))
