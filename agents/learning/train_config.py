"""What ``swarm train`` runs: the curriculum's stages, the validation split and ``TrainConfig``
(one dataclass, a docstring per field; a TOML file sets any of them)."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Literal

from contracts.errors import ConfigError


@dataclass(frozen=True)
class Stage:
    """One curriculum stage: the task gets harder from stage to stage, the weights carry over."""

    goal_radius_m: float
    dims: Literal[1, 2]
    """1: targets due north or south of the starts; 2: anywhere."""
    max_env_steps: int
    """Agent-swarm transitions (environment steps x E) at most in this stage."""
    lr_scale: float = 1.0
    """Learning rates are the config's times this."""
    noise_scale: float = 1.0
    """Exploration noise is the config's schedule times this."""
    speed_range: tuple[float, float] | None = None
    """Maximum speeds of this stage's episodes, m/s; None: the config's ``speed_range``."""


PAPER_CURRICULUM = (
    Stage(50.0, 1, 10_000),
    Stage(20.0, 1, 10_000),
    Stage(10.0, 2, 20_000),
    Stage(5.0, 2, 20_000, lr_scale=0.7, noise_scale=0.8),
    Stage(2.0, 2, 60_000, lr_scale=0.5, noise_scale=0.6),
)
"""Goal radius 50 m -> 2 m and 1-D -> 2-D, as in the paper, over the whole speed range; later
stages learn and explore less. 120k transitions at most, about 17 minutes here."""


VALIDATION_CASES = ((3, 1.0), (3, 12.0), (6, 4.0), (10, 4.0))
"""Random swarms (agents, maximum speed m/s) that pick the checkpoint and stop training early:
each must reach ``stop_at``. Random, not the paper's scenarios, which ``swarm eval`` scores."""
VALIDATION_SEED = 7_000_001
"""Their episodes' seed: no training episode and no ``swarm eval`` case uses it."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (``swarm train CONFIG.toml`` sets any of these)."""

    name: str = "navigation"
    """Run name: the output folder is ``<out_dir>/<name>``."""
    out_dir: str = "runs/train"
    seed: int = 1
    """Seeds torch, numpy and the environments."""
    algorithm: Literal["maddpg", "ddpg"] = "maddpg"
    """``maddpg``: decentralized actor, centralized critic (the paper); ``ddpg``: one centralized
    actor for the whole swarm (the paper's baseline; not exportable)."""
    credit: Literal["local", "difference"] = "local"
    """Each agent's reward: ``local`` eq. 8; ``difference`` the difference reward (paper's ref. 25)."""
    curriculum: bool = False
    """True: the ``stages`` in turn (the paper's curriculum); False: only the last stage's task,
    for the sum of all stages' budgets. False by default: on an equal budget here, the
    curriculum's stages were never mastered where the 2 m task from scratch was (docs/results.md)."""
    stages: tuple[Stage, ...] = PAPER_CURRICULUM
    agents: int = 3
    envs: int = 8
    """E, environments stepped together."""
    speed_range: tuple[float, float] = (1.0, 12.0)
    """Each episode's maximum speed is drawn log-uniformly from this, m/s."""
    size_m: float = 100.0
    crossing_fraction: float = 0.0
    """Share of training episodes (2-D stages) whose agents' paths all cross at one point at
    the same time (``EnvConfig.crossing_fraction``); evaluations fly independent random ones."""
    episode_steps: int = 400
    """Training episodes are truncated after this many decisions (bootstrapped, not terminal)."""
    hidden: int = 64
    reward_scale: float = 0.1
    """The learner sees rewards times this (eq. 8's +100 terms make large targets otherwise)."""
    shaping: float = 0.1
    """Progress reward ``shaping * (d - d') / (max_speed * period)``: about ``shaping`` per
    decision at full speed towards the target (potential-based in the limit gamma -> 1, Ng et
    al. 1999, so it hardly changes eq. 8's optimal policy). 0: eq. 8 alone."""
    goal_bonus: Literal["on_entry", "absorbing", "per_step"] = "on_entry"
    """How the learner is paid eq. 8's ``r_goal``. ``per_step`` as eq. 8 says, every decision
    in the goal. But then an agent waiting in its goal collects a stream worth r_goal / (1 -
    gamma) = 500, more than the swarm bonus (100) that ends it: the learned swarm avoids
    completing (docs/results.md). ``absorbing``: per step, and the swarm goal counts as an
    absorbing state that keeps paying it (its terminal step adds r_goal gamma / (1 - gamma)
    per agent), so completing is never worse than waiting. ``on_entry``: once on entering the
    goal, taken back on leaving it, so that only the swarm bonus pays for staying: with
    symmetry, the one that reached the targets first (docs/results.md)."""
    gamma: float = 0.98
    """Discount per decision. 0.98 (a horizon of about 5 s): on the 5 m stage at 1-12 m/s, 0.95
    learned nothing in 75k transitions where 0.98 reached 60 % (docs/results.md)."""
    symmetry: bool = True
    """Show each replay sample in a random one of the square's 8 frames (rotations and
    reflections, ``agents.learning.symmetry``): 8 times the data for the same flights."""
    n_step: int = 3
    """Rewards summed per stored transition before bootstrapping (n-step returns): the
    vehicle's velocity answers an action several decisions later."""
    tau: float = 0.005
    """Polyak factor of the target networks."""
    actor_lr: float = 1e-4
    critic_lr: float = 3e-4
    """With 3e-4 and 1e-3 success rose to 100 % and fell back to 20-40 % within 30k transitions."""
    grad_clip: float = 1.0
    target_noise: float = 0.1
    """Target policy smoothing (as in TD3): Gaussian noise on the target actor's actions."""
    critics: int = 2
    """2: twin critics and clipped double Q-learning (TD3); 1: the paper's single critic
    (``agents/configs/maddpg.toml``). With one critic its value estimate rose while the policy
    got worse, and a second seed never flew high_speed reliably; with two, both seeds did
    (docs/results.md)."""
    policy_delay: int = 2
    """Critic updates per actor and target-network update (TD3's 2; 1 updates both each time)."""
    preactivation_penalty: float = 0.01
    """Weight of the actor's squared outputs before tanh in its loss, so that tanh does not
    saturate (a saturated actor stops learning)."""
    buffer_size: int = 300_000
    batch_size: int = 256
    learning_starts: int = 5_000
    """Transitions collected with random actions before learning starts."""
    updates_per_step: int = 8
    """Gradient updates per environment step (of E transitions): E is one update per
    transition, which the lagging vehicle needs (a quarter of that learned nothing)."""
    noise_start: float = 0.4
    noise_end: float = 0.05
    """Gaussian exploration noise (normalized action units), annealed linearly within a stage."""
    noise_correlation_s: float = 1.0
    """Correlation time of the noise (a unit AR(1) process per agent and axis, as DDPG's
    Ornstein-Uhlenbeck noise): the vehicle's velocity answers within about a second, so noise
    that is new every 0.1 s decision hardly moves it. 0: white noise."""
    eval_every: int = 5_000
    """Transitions between evaluations."""
    eval_episodes: int = 32
    advance_at: float = 0.9
    """A stage is mastered when its evaluation success rate reaches this."""
    stop_at: float = 0.95
    """Early stop: the last stage's success rate, and each of ``VALIDATION_CASES``."""
    stop_episodes: int = 16
    """Episodes of each of ``VALIDATION_CASES`` (flown once the last stage reaches ``stop_at``)."""
    threads: int = 1
    """torch threads. One is as fast for these small layers (6.5 against 6.8 ms per update
    here), and two runs then fit two cores: with two threads beside another busy process an
    update took about 15 times longer."""

    @classmethod
    def from_toml(cls, path: Path, **overrides: Any) -> TrainConfig:
        data: dict[str, Any] = tomllib.loads(path.read_text())
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"{path}: unknown training options {sorted(unknown)}")
        if "stages" in data:
            data["stages"] = tuple(Stage(**_tuples(s)) for s in data["stages"])
        if "speed_range" in data:
            data["speed_range"] = tuple(data["speed_range"])
        return replace(cls(**data), **overrides)

    def stage_plan(self) -> tuple[Stage, ...]:
        """The stages to run: without the curriculum, the last stage's task for the whole
        budget, learning and exploring as a fresh learner does in the first stage."""
        if self.curriculum:
            return self.stages
        first, last = self.stages[0], self.stages[-1]
        return (
            replace(
                last,
                max_env_steps=sum(s.max_env_steps for s in self.stages),
                lr_scale=first.lr_scale,
                noise_scale=first.noise_scale,
            ),
        )


def _tuples(table: dict[str, Any]) -> dict[str, Any]:
    """A TOML table's lists as tuples (the configs are frozen and hashable)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
