"""The navigation task as a PettingZoo ``ParallelEnv`` (one environment; ``state()`` for a
centralized critic), so that other MARL libraries can train on it. The batched interface for
speed is ``agents.learning.env.SwarmNavigation``; this wraps a batch of one.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from agents.learning.env import STATE_FEATURES, EnvConfig, SwarmNavigation


class SwarmParallelEnv(ParallelEnv):
    """Agents ``uav_0`` ... ``uav_{N-1}``; actions are north/east velocities in m/s, bounded by
    the highest maximum speed an episode can draw (each episode's own, which the agents observe,
    limits them further)."""

    metadata = {"name": "swarm_navigation_v0", "render_modes": []}

    def __init__(self, config: EnvConfig | None = None) -> None:
        self.config = replace(config or EnvConfig(), envs=1)
        self.possible_agents = [f"uav_{i}" for i in range(self.config.agents)]
        self.agents: list[str] = []
        self._env = SwarmNavigation(self.config)
        dim = self._env.observations().shape[-1]
        self._observation_space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        speed = self.config.speed_range[1] if self.config.speed_range else self.config.max_speed
        self._action_space = spaces.Box(-speed, speed, (2,), np.float32)
        self.state_space = spaces.Box(-np.inf, np.inf, (STATE_FEATURES * self.config.agents,), np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._env.rng = np.random.default_rng(seed)
        obs = self._env.reset()[0]
        self.agents = list(self.possible_agents)
        return self._per_agent(obs), {a: {} for a in self.agents}

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        act = np.zeros((1, self.config.agents, 2))
        for i, agent in enumerate(self.possible_agents):
            if agent in actions:
                act[0, i] = actions[agent]
        out = self._env.step(act)
        done, cut = bool(out.terminated[0]), bool(out.truncated[0])
        agents = self.agents
        obs = self._per_agent(out.obs[0])
        rewards = {a: float(out.reward[0, i]) for i, a in enumerate(self.possible_agents) if a in agents}
        terminations = {a: done for a in agents}
        truncations = {a: cut for a in agents}
        infos = {
            a: {"in_goal": bool(out.in_goal[0, i]), "collided": bool(out.collided[0, i])}
            for i, a in enumerate(self.possible_agents)
            if a in agents
        }
        if done or cut:
            self.agents = []
        return {a: obs[a] for a in agents}, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return self._env.state()[0].astype(np.float32)

    def _per_agent(self, obs: np.ndarray) -> dict:
        return {a: obs[i].astype(np.float32) for i, a in enumerate(self.possible_agents)}
