"""``swarm train``: centralized training, decentralized execution on the batched environment.

The config and the curriculum are ``agents.learning.train_config``; metrics, checkpoints and provenance
``agents.learning.train_log``. Read this file top to bottom: ``Trainer.run`` collects a step of E
environments with annealed exploration noise, stores it, updates the learner, evaluates now and
then, moves to the next curriculum stage when the current one is mastered, stops early when the
last one is, checkpoints, and exports the actor.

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

import json
import math
import random
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from agents.learning.env import STATE_LAYOUT, EnvConfig, Step, SwarmNavigation
from agents.learning.evaluate import Act, Case, random_case, rollout
from agents.learning.export import OFFSET_SCALE_M, export_actor
from agents.learning.learners import MADDPG, CentralDDPG, LearnerConfig
from agents.learning.replay import NStep, ReplayBuffer
from agents.learning.symmetry import Frames, vector_layout
from agents.learning.train_config import VALIDATION_CASES, VALIDATION_SEED, Stage, TrainConfig
from agents.learning.train_log import MetricsLog, load_checkpoint, open_bar, provenance, save_checkpoint
from contracts.observation import Observation, observation_layout, observation_vector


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
        lc = LearnerConfig(
            config.agents,
            obs_dim,
            state_dim,
            config.hidden,
            config.tau,
            config.actor_lr,
            config.critic_lr,
            config.grad_clip,
            config.target_noise,
            config.preactivation_penalty,
            config.critics,
            config.policy_delay,
        )
        self.learner = MADDPG(lc) if config.algorithm == "maddpg" else CentralDDPG(lc)
        n = config.agents
        shapes = {
            "obs": (n, obs_dim),
            "next_obs": (n, obs_dim),
            "state": (n, state_dim),
            "next_state": (n, state_dim),
            "action": (n, 2),
            "reward": (n,),
            "discount": (),
        }
        self.buffer = ReplayBuffer(config.buffer_size, shapes, config.seed)
        self.n_step = NStep(config.n_step, config.gamma)
        self.frames = (
            Frames(
                obs=observation_layout(self.env.config.neighbours),
                state=STATE_LAYOUT,
                action=vector_layout("action", 1),
            )
            if config.symmetry
            else None
        )
        self.rng = np.random.default_rng(config.seed + 1)
        self._ar = np.zeros(0)
        """The exploration noise's AR(1) state, (E, N, 2)."""
        self.p = Progress()
        if resume and (self.out / "checkpoint.pt").exists():
            self._load()
        else:
            (self.out / "config.json").write_text(json.dumps(asdict(config), indent=2))
        self.log = MetricsLog(self.out)
        self.bar = open_bar(sum(s.max_env_steps for s in self.plan), self.p.transitions, progress_bar)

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
            completed = self.n_step.push(
                obs=obs,
                state=_rows(state, c.agents),
                action=action,
                reward=self._learner_reward(out, before),
                next_obs=out.obs,
                next_state=_rows(next_state, c.agents),
                terminated=out.terminated,
                ended=ended,
            )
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
        return SwarmNavigation(
            EnvConfig(
                agents=c.agents,
                envs=envs,
                size_m=(c.size_m, c.size_m),
                speed_range=speeds,
                goal_radius_m=stage.goal_radius_m,
                dims=stage.dims,
                max_steps=_eval_steps(c.size_m, speeds[0]) if evaluation else c.episode_steps,
                credit=c.credit,
                crossing_fraction=0.0 if evaluation else c.crossing_fraction,
            ),
            seed=seed,
        )

    def _learner_reward(self, out: Step, before: np.ndarray) -> np.ndarray:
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
        a = self.learner.act(
            torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(_rows(state, c.agents), dtype=torch.float32)
        ).numpy()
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
        row = {
            "charts/transitions": self.p.transitions,
            "charts/stage": self.p.stage,
            "charts/wall_s": round(self.p.wall_s, 1),
            "charts/episodes": self.p.episodes,
            "charts/noise": self._noise(),
            "charts/episode_return": float(np.mean(returns)) if returns else None,
            "eval/success_rate": rollout(stage_case, self._as_act(c.agents), seed, end_on_collision=True)[
                "success_rate"
            ],
            **losses,
        }
        if self.p.stage == len(self.plan) - 1 and row["eval/success_rate"] >= c.stop_at:
            for agents, speed in VALIDATION_CASES:
                case = random_case(agents, speed, episodes=c.stop_episodes)
                if c.algorithm == "maddpg" or agents == c.agents:  # one DDPG actor flies N = agents only
                    row[_validation_key(agents, speed)] = rollout(
                        case, self._as_act(agents), VALIDATION_SEED, end_on_collision=True
                    )["success_rate"]
        self.p.history.append(row)
        if (score := _score(row)) is not None and score > self.p.best_score and c.algorithm == "maddpg":
            self.p.best_score = score
            export_actor(
                self.learner.actor,
                self.out / "best.npz",
                trained={**asdict(c), "result": row, "provenance": self.provenance},
            )
        self.log.write(self.p.history)
        self.bar.set_postfix(stage=self.p.stage, success=f"{row['eval/success_rate']:.2f}")

    def _as_act(self, n: int) -> Act:
        """The current actor as an ``evaluate.Act`` for swarms of ``n``: from the agents'
        ``Observation``, through the exported actor's input layout, as the agent process would
        fly it."""

        def act(obs: Observation, speeds: np.ndarray) -> np.ndarray:
            vec = observation_vector(obs, speeds, OFFSET_SCALE_M)
            rows = torch.as_tensor(vec.reshape(-1, n, vec.shape[1]), dtype=torch.float32)
            return self.learner.act(rows, None).numpy().reshape(-1, 2) * speeds[:, None]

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
        rngs = {
            "numpy": self.rng.bit_generator.state,
            "torch": torch.get_rng_state(),
            "buffer": self.buffer.rng.bit_generator.state,
        }
        save_checkpoint(self.out, self.learner.modules(), asdict(self.p), rngs, self.buffer)

    def _load(self) -> None:
        progress, rngs = load_checkpoint(self.out, self.learner.modules(), self.buffer)
        self.p = Progress(**progress)
        self.rng.bit_generator.state = rngs["numpy"]
        torch.set_rng_state(rngs["torch"])
        self.buffer.rng.bit_generator.state = rngs["buffer"]

    def _finish(self) -> Path:
        from agents.learning.plots import plot_curve

        plot_curve(self.out / "metrics.csv", self.out / "curve.png", title=self.c.name)
        path = self.out / "policy.npz"
        if self.c.algorithm == "maddpg":
            export_actor(
                self.learner.actor,
                self.out / "last.npz",
                trained={**asdict(self.c), "result": self.p.history[-1], "provenance": self.provenance},
            )
            shutil.copyfile(self.out / ("best.npz" if (self.out / "best.npz").exists() else "last.npz"), path)
        return path


def _validation_key(agents: int, speed: float) -> str:
    return f"val/random_{agents}_{speed:g}"


def _score(row: dict) -> float | None:
    """An evaluation's worst success rate over the last stage and ``VALIDATION_CASES``; None
    when they were not flown (the last stage was not mastered)."""
    flown = [v for k, v in row.items() if k.startswith("val/")]
    return min([row["eval/success_rate"]] + flown) if flown else None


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
