"""``swarm train``: centralized training, decentralized execution on the batched environment.

Read top to bottom: the config (a dataclass, a docstring per field), the curriculum, then
``Trainer.run``: collect a step of E environments with annealed exploration noise, store it,
update the learner, evaluate now and then, move to the next curriculum stage when the current
one is mastered, stop early when the last one is, checkpoint, and export the actor.

Logs go to ``<out>/metrics.csv`` and TensorBoard (``<out>/tb``) under namespaced keys
(``charts/``, ``loss/``, ``eval/``); ``<out>/checkpoint.pt`` (+ ``replay.npz``) resumes a run;
``<out>/curve.png`` is the training curve. The actor is exported as ``<out>/best.npz`` whenever
an evaluation of the validation swarms beats the best so far (its worst success rate, as
stable-baselines3's EvalCallback keeps its best model), as ``<out>/last.npz`` at the end, and
``<out>/policy.npz`` is the best one (the last one when the validation swarms were never flown).

The splits: training flies the curriculum's episodes (seeds ``seed + 100 * stage``); checkpoints
are picked, and training stopped, on ``VALIDATION_CASES``, random swarms from their own seed
``VALIDATION_SEED``; ``swarm eval`` scores the test split, the paper's scenarios and random swarms
from its own seeds, none of which training or selection ever flies.
"""

from __future__ import annotations

import csv
import json
import math
import random
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from agents.env import STATE_LAYOUT, EnvConfig, SwarmNavigation
from agents.evaluate import Act, Case, random_case, rollout
from agents.export import OFFSET_SCALE_M, export_actor
from agents.learners import MADDPG, CentralDDPG, LearnerConfig
from agents.replay import NStep, ReplayBuffer
from agents.symmetry import Frames, vector_layout
from contracts.errors import ConfigError
from contracts.observation import Observation, observation_layout, observation_vector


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
    reflections, ``agents.symmetry``): 8 times the data for the same flights."""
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
    def from_toml(cls, path: Path, **overrides: object) -> TrainConfig:
        data = tomllib.loads(path.read_text())
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"{path}: unknown training options {sorted(unknown)}")
        if "stages" in data:
            data["stages"] = tuple(Stage(**{k: tuple(v) if isinstance(v, list) else v for k, v in s.items()})
                                   for s in data["stages"])
        if "speed_range" in data:
            data["speed_range"] = tuple(data["speed_range"])
        return replace(cls(**data), **overrides)

    def stage_plan(self) -> tuple[Stage, ...]:
        """The stages to run: without the curriculum, the last stage's task for the whole
        budget, learning and exploring as a fresh learner does in the first stage."""
        if self.curriculum:
            return self.stages
        first, last = self.stages[0], self.stages[-1]
        return (replace(last, max_env_steps=sum(s.max_env_steps for s in self.stages), lr_scale=first.lr_scale,
                        noise_scale=first.noise_scale),)


@dataclass
class Progress:
    """What a checkpoint restores besides the weights."""

    transitions: int = 0
    stage: int = 0
    stage_start: int = 0
    episodes: int = 0
    wall_s: float = 0.0
    done: bool = False
    history: list[dict] = field(default_factory=list)
    best_score: float = -1.0
    """The best evaluation so far by ``_score`` (its actor is ``best.npz``)."""


class Trainer:
    def __init__(self, config: TrainConfig, resume: bool = False, progress_bar: bool = True) -> None:
        self.c = config
        self.out = Path(config.out_dir) / config.name
        self.out.mkdir(parents=True, exist_ok=True)
        self.provenance = provenance()
        """The command and the code this run (or this resumption of it) started with."""
        torch.set_num_threads(config.threads)
        _seed_everything(config.seed)
        self.plan = config.stage_plan()
        self.env = self._make_env(self.plan[0], config.envs, config.seed)
        obs_dim, state_dim = self.env.observations().shape[-1], self.env.state().shape[-1] // config.agents
        lc = LearnerConfig(config.agents, obs_dim, state_dim, config.hidden, config.tau,
                           config.actor_lr, config.critic_lr, config.grad_clip, config.target_noise,
                           config.preactivation_penalty, config.critics, config.policy_delay)
        self.learner = MADDPG(lc) if config.algorithm == "maddpg" else CentralDDPG(lc)
        n = config.agents
        shapes = {"obs": (n, obs_dim), "next_obs": (n, obs_dim), "state": (n, state_dim),
                  "next_state": (n, state_dim), "action": (n, 2), "reward": (n,), "discount": ()}
        self.buffer = ReplayBuffer(config.buffer_size, shapes, config.seed)
        self.n_step = NStep(config.n_step, config.gamma)
        self.frames = Frames(obs=observation_layout(self.env.config.neighbours), state=STATE_LAYOUT,
                             action=vector_layout("action", 1)) if config.symmetry else None
        self.rng = np.random.default_rng(config.seed + 1)
        self._ar = np.zeros(0)
        """The exploration noise's AR(1) state, (E, N, 2)."""
        self.p = Progress()
        if resume and (self.out / "checkpoint.pt").exists():
            self._load()
        else:
            (self.out / "config.json").write_text(json.dumps(asdict(config), indent=2))
        self.log = _Log(self.out)
        self.bar = _bar(sum(s.max_env_steps for s in self.plan), self.p.transitions, progress_bar)

    # ------------------------------------------------------------------ the loop
    def run(self) -> Path:
        """Train until the plan is done or the last stage is mastered; returns the exported policy."""
        c = self.c
        start = time.perf_counter() - self.p.wall_s
        self.env = self._make_env(self.stage, c.envs, c.seed + 100 * self.p.stage + self.p.transitions)
        self.learner.set_learning_rate(self.stage.lr_scale)
        obs, state = self.env.reset(), self.env.state()
        returns, ep_return = [], np.zeros(c.envs)
        next_eval = self.p.transitions + c.eval_every
        while not self.p.done:
            action = self._explore(obs, state)
            before = self.env.distance()
            out = self.env.step(action * self.env.max_speed[:, None, None])
            next_state = self.env.state()
            ended = out.terminated | out.truncated
            completed = self.n_step.push(obs=obs, state=_rows(state, c.agents), action=action,
                                         reward=self._learner_reward(out, before), next_obs=out.obs,
                                         next_state=_rows(next_state, c.agents), terminated=out.terminated,
                                         ended=ended)
            if completed:
                self.buffer.add(**completed)
            ep_return += out.reward.mean(axis=1)
            obs, state = out.obs, next_state
            if ended.any():
                returns += ep_return[ended].tolist()
                ep_return[ended] = 0.0
                self.p.episodes += int(ended.sum())
                obs, state = self.env.reset(mask=ended), self.env.state()
            self.p.transitions += c.envs
            self.bar.update(c.envs)
            losses = self._learn()
            if self.p.transitions >= next_eval:
                next_eval += c.eval_every
                self.p.wall_s = time.perf_counter() - start
                self._evaluate(losses, returns)
                returns = []
                if self._advance():
                    obs, state = self.env.reset(), self.env.state()
                    self.n_step.clear()  # what was open belongs to the previous stage's episodes
                    ep_return[:] = 0.0
                self._save()
        self.bar.close()
        self.log.close()
        return self._finish()

    @property
    def stage(self) -> Stage:
        return self.plan[self.p.stage]

    def _make_env(self, stage: Stage, envs: int, seed: int, evaluation: bool = False) -> SwarmNavigation:
        """The stage's task: for training with truncated episodes and crossing ones, for an
        evaluation with episodes long enough at the slowest speed and independent random ones."""
        c = self.c
        speeds = stage.speed_range or c.speed_range
        return SwarmNavigation(EnvConfig(agents=c.agents, envs=envs, size_m=(c.size_m, c.size_m), speed_range=speeds,
                                         goal_radius_m=stage.goal_radius_m, dims=stage.dims,
                                         max_steps=_eval_steps(c.size_m, speeds[0]) if evaluation else c.episode_steps,
                                         credit=c.credit, crossing_fraction=0.0 if evaluation else c.crossing_fraction),
                               seed=seed)

    def _learner_reward(self, out, before: np.ndarray) -> np.ndarray:
        """(E, N) what the learner is paid for a step: eq. 8 (or the difference reward) with
        ``goal_bonus``, scaled, plus the progress term. ``before``: (E, N) distances before it."""
        c, env = self.c, self.env
        progress = (before - out.distance) / (env.max_speed[:, None] * env.config.period_s)
        reward, r_goal = out.reward, env.config.r_goal
        if c.goal_bonus == "on_entry":
            reward = reward - r_goal * (before <= env.config.goal_radius_m)
        elif c.goal_bonus == "absorbing":
            swarm = out.in_goal.all(axis=1, keepdims=True)
            reward = reward + swarm * (r_goal * c.gamma / (1.0 - c.gamma))
        return c.reward_scale * reward + c.shaping * progress

    def _explore(self, obs: np.ndarray, state: np.ndarray) -> np.ndarray:
        """(E, N, 2) normalized actions: the noise alone (at scale 1) before learning starts,
        then actor + noise."""
        c = self.c
        unit = self._unit_noise(obs.shape[:2] + (2,))
        if self.buffer.size < c.learning_starts:
            return np.clip(unit, -1.0, 1.0)
        a = self.learner.act(torch.as_tensor(obs, dtype=torch.float32),
                             torch.as_tensor(_rows(state, c.agents), dtype=torch.float32)).numpy()
        return np.clip(a + self._noise() * unit, -1.0, 1.0)

    def _unit_noise(self, shape: tuple[int, ...]) -> np.ndarray:
        """The next step of the unit-variance AR(1) noise with ``noise_correlation_s``."""
        tc = self.c.noise_correlation_s
        rho = math.exp(-self.env.config.period_s / tc) if tc > 0 else 0.0
        if self._ar.shape != shape:
            self._ar = self.rng.standard_normal(shape)
        self._ar = rho * self._ar + math.sqrt(1.0 - rho * rho) * self.rng.standard_normal(shape)
        return self._ar

    def _noise(self) -> float:
        c, s = self.c, self.stage
        frac = min(1.0, (self.p.transitions - self.p.stage_start) / s.max_env_steps)
        return s.noise_scale * (c.noise_start + frac * (c.noise_end - c.noise_start))

    def _learn(self) -> dict[str, float]:
        if self.buffer.size < self.c.learning_starts:
            return {}
        losses: dict[str, float] = {}
        for _ in range(self.c.updates_per_step):
            batch = self.buffer.sample(self.c.batch_size)
            if self.frames is not None:
                batch = self.frames.augment(batch, FRAME_FIELDS)
            losses = self.learner.update(batch)
        return losses

    # ------------------------------------------------------------------ evaluation and stages
    def _evaluate(self, losses: dict[str, float], returns: list[float]) -> None:
        c = self.c
        seed = 10_000 + self.p.transitions
        env = self._make_env(self.stage, c.eval_episodes, seed, evaluation=True)
        stage_case = Case(f"stage {self.p.stage}", env.config, None, None)
        row = {"charts/transitions": self.p.transitions, "charts/stage": self.p.stage,
               "charts/wall_s": round(self.p.wall_s, 1), "charts/episodes": self.p.episodes,
               "charts/noise": self._noise(), "charts/episode_return": float(np.mean(returns)) if returns else None,
               "eval/success_rate": rollout(stage_case, self._as_act(c.agents), seed)["success_rate"], **losses}
        if self.p.stage == len(self.plan) - 1 and row["eval/success_rate"] >= c.stop_at:
            for agents, speed in VALIDATION_CASES:
                case = random_case(agents, speed, episodes=c.stop_episodes)
                if c.algorithm == "maddpg" or agents == c.agents:  # one DDPG actor flies N = agents only
                    row[_validation_key(agents, speed)] = rollout(case, self._as_act(agents),
                                                                  VALIDATION_SEED)["success_rate"]
        self.p.history.append(row)
        if (score := _score(row)) is not None and score > self.p.best_score and c.algorithm == "maddpg":
            self.p.best_score = score
            export_actor(self.learner.actor, self.out / "best.npz",
                         trained={**asdict(c), "result": row, "provenance": self.provenance})
        self.log.write(self.p.history)
        self.bar.set_postfix(stage=self.p.stage, success=f"{row['eval/success_rate']:.2f}")

    def _as_act(self, n: int) -> Act:
        """The current actor as an ``evaluate.Act`` for swarms of ``n``: from the agents'
        ``Observation``, through the exported actor's input layout, as the agent process would
        fly it."""

        def act(obs: Observation, speeds: np.ndarray) -> np.ndarray:
            vec = observation_vector(obs, speeds, OFFSET_SCALE_M)
            vec = torch.as_tensor(vec.reshape(-1, n, vec.shape[1]), dtype=torch.float32)
            return self.learner.act(vec, None).numpy().reshape(-1, 2) * speeds[:, None]
        return act

    def _advance(self) -> bool:
        """Next stage when mastered or out of budget; ``done`` when the last one is. True on a change."""
        row, last = self.p.history[-1], self.p.stage == len(self.plan) - 1
        used = self.p.transitions - self.p.stage_start
        mastered = row["eval/success_rate"] >= (self.c.stop_at if last else self.c.advance_at)
        if last:
            scenarios = [v for k, v in row.items() if k.startswith("val/")]
            if mastered and scenarios and all(v >= self.c.stop_at for v in scenarios):
                self.p.done = True
            elif used >= self.stage.max_env_steps:
                self.p.done = True
            return False
        if not (mastered or used >= self.stage.max_env_steps):
            return False
        self.p.stage += 1
        self.p.stage_start = self.p.transitions
        self.env = self._make_env(self.stage, self.c.envs, self.c.seed + 100 * self.p.stage)
        self.learner.set_learning_rate(self.stage.lr_scale)
        return True

    # ------------------------------------------------------------------ files
    def _save(self) -> None:
        state = {k: m.state_dict() for k, m in self.learner.modules().items()}
        state["progress"] = asdict(self.p)
        state["rng"] = {"numpy": self.rng.bit_generator.state, "torch": torch.get_rng_state(),
                        "buffer": self.buffer.rng.bit_generator.state}
        tmp = self.out / "checkpoint.pt.tmp"
        torch.save(state, tmp)
        self.buffer.save(self.out / "replay.npz")
        tmp.replace(self.out / "checkpoint.pt")

    def _load(self) -> None:
        state = torch.load(self.out / "checkpoint.pt", weights_only=False)
        for k, m in self.learner.modules().items():
            m.load_state_dict(state[k])
        self.p = Progress(**state["progress"])
        self.rng.bit_generator.state = state["rng"]["numpy"]
        torch.set_rng_state(state["rng"]["torch"])
        self.buffer.load(self.out / "replay.npz")
        self.buffer.rng.bit_generator.state = state["rng"]["buffer"]

    def _finish(self) -> Path:
        from agents.plots import plot_curve

        plot_curve(self.out / "metrics.csv", self.out / "curve.png", title=self.c.name)
        path = self.out / "policy.npz"
        if self.c.algorithm == "maddpg":
            export_actor(self.learner.actor, self.out / "last.npz",
                         trained={**asdict(self.c), "result": self.p.history[-1], "provenance": self.provenance})
            shutil.copyfile(self.out / ("best.npz" if (self.out / "best.npz").exists() else "last.npz"), path)
        return path


def _validation_key(agents: int, speed: float) -> str:
    return f"val/random_{agents}_{speed:g}"


def _score(row: dict) -> float | None:
    """An evaluation's worst success rate over the last stage and ``VALIDATION_CASES``; None
    when they were not flown (the last stage was not mastered)."""
    flown = [v for k, v in row.items() if k.startswith("val/")]
    return min([row["eval/success_rate"]] + flown) if flown else None


def provenance() -> dict:
    """How a run is made, for its actors' specs: the command line, the software version and, in
    a git checkout, the commit (with ``+changes`` when tracked files differ from it)."""
    from contracts import __version__

    out = {"command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]), "software_version": __version__}
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
        out["git_commit"] = commit + ("+changes" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return out


FRAME_FIELDS = {"obs": "obs", "next_obs": "obs", "state": "state", "next_state": "state", "action": "action"}
"""The layout of each replay field that turns with the frame."""


def _rows(state: np.ndarray, n: int) -> np.ndarray:
    """(E, N * S) flat global state -> (E, N, S) per-agent rows."""
    return state.reshape(state.shape[0], n, -1)


def _eval_steps(size_m: float, lowest_speed: float) -> int:
    """Decisions an evaluation episode may take: the diagonal at the lowest speed, twice."""
    return int(math.ceil(2 * size_m * math.sqrt(2) / lowest_speed / 0.1))


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class _Log:
    """metrics.csv (one row per evaluation) and TensorBoard, when it is installed."""

    def __init__(self, out: Path) -> None:
        self.path = out / "metrics.csv"
        self.tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(out / "tb"))
        except ImportError:
            pass

    def write(self, history: list[dict]) -> None:
        """Rewrite the CSV from every row so far (later rows may add columns); the last row to
        TensorBoard."""
        rows = [{k: ("" if v is None else v) for k, v in r.items()} for r in history]
        keys = list(dict.fromkeys(k for r in rows for k in r))
        with self.path.open("w", newline="") as f:
            w = csv.DictWriter(f, keys)
            w.writeheader()
            w.writerows(rows)
        row = history[-1]
        if self.tb is not None:
            step = int(row["charts/transitions"])
            for k, v in row.items():
                if isinstance(v, (int, float)) and k != "charts/transitions":
                    self.tb.add_scalar(k, v, step)

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def _bar(total: int, done: int, enabled: bool):
    try:
        from tqdm import tqdm
    except ImportError:
        enabled = False
    if not enabled:
        return _NoBar()
    return tqdm(total=total, initial=done, unit="tr", unit_scale=True, dynamic_ncols=True)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def set_postfix(self, **kw: object) -> None:
        pass

    def close(self) -> None:
        pass
