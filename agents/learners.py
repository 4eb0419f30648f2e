"""The learners: MADDPG with a centralized critic (the paper's method) and centralized DDPG
(its baseline), over replay batches from ``agents.replay``.

A batch (B transitions of a swarm of N) holds ``obs`` (B, N, D), ``state`` (B, N, S) per-agent
rows of the global state, ``action`` (B, N, 2) normalized, ``reward`` (B, N), ``next_obs``,
``next_state`` and ``discount`` (B,): the factor of the bootstrapped value in the target, gamma
** n for an n-step transition, 0 where the episode terminated (``agents.replay.NStep``).

MADDPG here shares one actor and one critic among the agents (they are interchangeable, and a
shared actor is what lets a policy trained with 3 agents fly 50). Agent i's critic sees the
global state and every action from its own point of view: its own rows first, then the others'
in index order. The actor of agent i is improved through Q_i with the other agents' actions
taken from the buffer, as in MADDPG.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from agents.networks import ACTION_DIM, Actor, Critic, soft_update

Batch = dict[str, torch.Tensor]


@dataclass(frozen=True)
class LearnerConfig:
    """What the learners need of ``TrainConfig``."""

    agents: int
    obs_dim: int
    state_dim: int
    """S, global-state features per agent."""
    hidden: int
    tau: float
    actor_lr: float
    critic_lr: float
    grad_clip: float
    target_noise: float
    """Target policy smoothing (TD3): noise on the target actions, normalized units."""
    preactivation_penalty: float


def agent_views(n: int) -> torch.Tensor:
    """(N, N) index: row i is agent i first, then the others in index order."""
    return torch.tensor([[i] + [j for j in range(n) if j != i] for i in range(n)])


class MADDPG:
    """One shared decentralized actor, one shared centralized critic, their target copies."""

    def __init__(self, c: LearnerConfig) -> None:
        self.c = c
        self.actor, self.critic = self._networks(c)
        self.actor_target, self.critic_target = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr, fused=True)
        self.views = agent_views(c.agents)

    @staticmethod
    def _networks(c: LearnerConfig) -> tuple[Actor, Critic]:
        """The per-agent actor; the critic reads every observation and state row and action."""
        n = c.agents
        return Actor(c.obs_dim, c.hidden), Critic(n * (c.state_dim + c.obs_dim), n * ACTION_DIM, c.hidden)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        """obs (E, N, D) -> normalized actions (E, N, 2). The state (E, N, S) is for learners
        whose actor reads it (none here)."""
        return self.actor(obs)

    def _q(self, critic: Critic, state: torch.Tensor, obs: torch.Tensor, action: torch.Tensor,
           agent: torch.Tensor) -> torch.Tensor:
        """Q of ``agent`` (B,) from its own view of the global state (B, N, S), every agent's
        observation (B, N, D) and the joint action (B, N, 2) -> (B,)."""
        b = state.shape[0]
        view = self.views[agent]  # (B, N): the agent first, then the others
        rows = torch.arange(b)[:, None]
        x = torch.cat([obs[rows, view].reshape(b, -1), state[rows, view].reshape(b, -1)], dim=1)
        return critic(x, action[rows, view].reshape(b, -1)).squeeze(-1)

    def update(self, batch: Batch) -> dict[str, float]:
        """One critic and one actor step. Each sampled transition is seen by one of its agents,
        drawn at random: N times fewer critic passes than judging it from every view."""
        c, n = self.c, self.c.agents
        b = batch["obs"].shape[0]
        agent = torch.randint(0, n, (b,))
        rows = torch.arange(b)
        with torch.no_grad():
            next_a = self.actor_target(batch["next_obs"])  # (B, N, 2)
            smoothing = (c.target_noise * torch.randn_like(next_a)).clamp(-2 * c.target_noise, 2 * c.target_noise)
            next_a = (next_a + smoothing).clamp(-1.0, 1.0)
            q_next = self._q(self.critic_target, batch["next_state"], batch["next_obs"], next_a, agent)
            y = batch["reward"][rows, agent] + batch["discount"] * q_next
        q = self._q(self.critic, batch["state"], batch["obs"], batch["action"], agent)
        critic_loss = F.mse_loss(q, y)
        _step(self.critic_opt, critic_loss, self.critic, c.grad_clip)

        pre = self.actor.preactivation(batch["obs"][rows, agent])  # (B, 2)
        own = torch.tanh(pre)
        mine = torch.nn.functional.one_hot(agent, n).bool()[:, :, None]
        joint = torch.where(mine, own[:, None], batch["action"])  # the agent's action from the actor
        actor_loss = -self._q(self.critic, batch["state"], batch["obs"], joint, agent).mean() \
            + c.preactivation_penalty * pre.pow(2).mean()
        _step(self.actor_opt, actor_loss, self.actor, c.grad_clip)

        soft_update(self.actor_target, self.actor, c.tau)
        soft_update(self.critic_target, self.critic, c.tau)
        return {"loss/critic": critic_loss.item(), "loss/actor": actor_loss.item(), "q/mean": q.mean().item()}

    def set_learning_rate(self, scale: float) -> None:
        _set_lr(self.actor_opt, self.c.actor_lr * scale)
        _set_lr(self.critic_opt, self.c.critic_lr * scale)

    def modules(self) -> dict[str, torch.nn.Module | torch.optim.Optimizer]:
        return {"actor": self.actor, "critic": self.critic, "actor_target": self.actor_target,
                "critic_target": self.critic_target, "actor_opt": self.actor_opt, "critic_opt": self.critic_opt}


class CentralDDPG(MADDPG):
    """The paper's centralized baseline: one actor reads every agent's observation and outputs
    the whole swarm's action; one critic judges it on the summed (team) reward."""

    @staticmethod
    def _networks(c: LearnerConfig) -> tuple[Actor, Critic]:
        n = c.agents
        return Actor(n * c.obs_dim, c.hidden, out_dim=n * ACTION_DIM), Critic(n * c.state_dim, n * ACTION_DIM, c.hidden)

    def _joint_act(self, actor: Actor, obs: torch.Tensor) -> torch.Tensor:
        return actor(obs.flatten(1)).reshape(obs.shape[0], self.c.agents, ACTION_DIM)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        return self._joint_act(self.actor, obs)

    def update(self, batch: Batch) -> dict[str, float]:
        c = self.c
        team = batch["reward"].sum(dim=1, keepdim=True)
        with torch.no_grad():
            q_next = self.critic_target(batch["next_state"].flatten(1),
                                        self._joint_act(self.actor_target, batch["next_obs"]).flatten(1))
            y = team + batch["discount"][:, None] * q_next
        q = self.critic(batch["state"].flatten(1), batch["action"].flatten(1))
        critic_loss = F.mse_loss(q, y)
        _step(self.critic_opt, critic_loss, self.critic, c.grad_clip)
        pre = self.actor.preactivation(batch["obs"].flatten(1))
        actor_loss = -self.critic(batch["state"].flatten(1), torch.tanh(pre)).mean() \
            + c.preactivation_penalty * pre.pow(2).mean()
        _step(self.actor_opt, actor_loss, self.actor, c.grad_clip)
        soft_update(self.actor_target, self.actor, c.tau)
        soft_update(self.critic_target, self.critic, c.tau)
        return {"loss/critic": critic_loss.item(), "loss/actor": actor_loss.item(), "q/mean": q.mean().item()}


def _step(opt: torch.optim.Optimizer, loss: torch.Tensor, module: torch.nn.Module, clip: float) -> None:
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(module.parameters(), clip)
    opt.step()


def _set_lr(opt: torch.optim.Optimizer, lr: float) -> None:
    for group in opt.param_groups:
        group["lr"] = lr
