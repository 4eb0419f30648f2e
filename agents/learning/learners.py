"""The learners: MADDPG with a centralized critic (the paper's method) and centralized DDPG
(its baseline), over replay batches from ``agents.learning.replay``.

A batch (B transitions of a swarm of N) holds ``obs`` (B, N, D), ``state`` (B, N, S) per-agent
rows of the global state, ``action`` (B, N, 2) normalized, ``reward`` (B, N), ``next_obs``,
``next_state`` and ``discount`` (B,): the factor of the bootstrapped value in the target, gamma
** n for an n-step transition, 0 where the episode terminated (``agents.learning.replay.NStep``).

MADDPG here shares one actor and one critic among the agents (they are interchangeable, and a
shared actor is what lets a policy trained with 3 agents fly 50). Agent i's critic sees the
global state and every action from its own point of view: its own rows first, then the others'
in index order. The actor of agent i is improved through Q_i with the other agents' actions
taken from the buffer, as in MADDPG.

Both learners can use TD3's two stabilizers (Fujimoto et al. 2018) besides its target policy
smoothing: ``critics = 2`` learns twin critics and bootstraps from the smaller of their target
values (clipped double Q-learning, against the critic's overestimation), and ``policy_delay``
updates the actor and the target networks once per that many critic updates.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from agents.learning.networks import ACTION_DIM, Actor, Critic, soft_update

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
    critics: int = 1
    """1: the paper's critic; 2: twin critics, the target from the smaller (TD3)."""
    policy_delay: int = 1
    """Critic updates per actor (and target network) update (TD3: 2)."""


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
        self.updates = 0
        self._actor_loss = float("nan")

    @staticmethod
    def _networks(c: LearnerConfig) -> tuple[Actor, Critic]:
        """The per-agent actor; the critic reads every observation and state row and action."""
        n = c.agents
        return Actor(c.obs_dim, c.hidden), Critic(
            n * (c.state_dim + c.obs_dim), n * ACTION_DIM, c.hidden, members=c.critics
        )

    @torch.no_grad()
    def act(self, obs: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        """obs (E, N, D) -> normalized actions (E, N, 2). The state (E, N, S) is for learners
        whose actor reads it (none here)."""
        return self.actor(obs)

    def _q(
        self, critic: Critic, state: torch.Tensor, obs: torch.Tensor, action: torch.Tensor, agent: torch.Tensor
    ) -> torch.Tensor:
        """Q of ``agent`` (B,) from its own view of the global state (B, N, S), every agent's
        observation (B, N, D) and the joint action (B, N, 2) -> (members, B)."""
        b = state.shape[0]
        view = self.views[agent]  # (B, N): the agent first, then the others
        rows = torch.arange(b)[:, None]
        x = torch.cat([obs[rows, view].reshape(b, -1), state[rows, view].reshape(b, -1)], dim=1)
        return critic(x, action[rows, view].reshape(b, -1))

    def update(self, batch: Batch) -> dict[str, float]:
        """One critic step, and every ``policy_delay``-th time an actor step and the targets.
        Each sampled transition is seen by one of its agents, drawn at random: N times fewer
        critic passes than judging it from every view."""
        c, n = self.c, self.c.agents
        b = batch["obs"].shape[0]
        agent = torch.randint(0, n, (b,))
        rows = torch.arange(b)
        with torch.no_grad():
            next_a = self._smoothed(self.actor_target(batch["next_obs"]))  # (B, N, 2)
            q_next = self._q(self.critic_target, batch["next_state"], batch["next_obs"], next_a, agent)
            y = batch["reward"][rows, agent] + batch["discount"] * q_next.min(dim=0).values
        q = self._q(self.critic, batch["state"], batch["obs"], batch["action"], agent)
        critic_loss = _critic_loss(q, y)
        _step(self.critic_opt, critic_loss, self.critic, c.grad_clip)
        if self._actor_due():
            pre = self.actor.preactivation(batch["obs"][rows, agent])  # (B, 2)
            mine = torch.nn.functional.one_hot(agent, n).bool()[:, :, None]
            joint = torch.where(mine, torch.tanh(pre)[:, None], batch["action"])  # the agent's action from the actor
            actor_loss = (
                -self._q(self.critic, batch["state"], batch["obs"], joint, agent)[0].mean()
                + c.preactivation_penalty * pre.pow(2).mean()
            )
            self._improve_actor(actor_loss)
        return self._metrics(critic_loss, q)

    def _smoothed(self, action: torch.Tensor) -> torch.Tensor:
        """Target policy smoothing: clipped Gaussian noise on the target actor's actions."""
        sigma = self.c.target_noise
        return (action + (sigma * torch.randn_like(action)).clamp(-2 * sigma, 2 * sigma)).clamp(-1.0, 1.0)

    def _actor_due(self) -> bool:
        self.updates += 1
        return self.updates % self.c.policy_delay == 0

    def _improve_actor(self, actor_loss: torch.Tensor) -> None:
        """An actor step, then the target networks follow."""
        _step(self.actor_opt, actor_loss, self.actor, self.c.grad_clip)
        soft_update(self.actor_target, self.actor, self.c.tau)
        soft_update(self.critic_target, self.critic, self.c.tau)
        self._actor_loss = actor_loss.item()

    def _metrics(self, critic_loss: torch.Tensor, q: torch.Tensor) -> dict[str, float]:
        """The actor's loss is its latest (it is not computed at every update)."""
        return {"loss/critic": critic_loss.item(), "loss/actor": self._actor_loss, "q/mean": q[0].mean().item()}

    def set_learning_rate(self, scale: float) -> None:
        _set_lr(self.actor_opt, self.c.actor_lr * scale)
        _set_lr(self.critic_opt, self.c.critic_lr * scale)

    def modules(self) -> dict[str, torch.nn.Module | torch.optim.Optimizer]:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "actor_target": self.actor_target,
            "critic_target": self.critic_target,
            "actor_opt": self.actor_opt,
            "critic_opt": self.critic_opt,
        }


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
        team = batch["reward"].sum(dim=1)
        with torch.no_grad():
            next_a = self._joint_act(self.actor_target, batch["next_obs"])
            q_next = self.critic_target(batch["next_state"].flatten(1), next_a.flatten(1))
            y = team + batch["discount"] * q_next.min(dim=0).values
        q = self.critic(batch["state"].flatten(1), batch["action"].flatten(1))
        critic_loss = _critic_loss(q, y)
        _step(self.critic_opt, critic_loss, self.critic, self.c.grad_clip)
        if self._actor_due():
            pre = self.actor.preactivation(batch["obs"].flatten(1))
            actor_loss = (
                -self.critic(batch["state"].flatten(1), torch.tanh(pre))[0].mean()
                + self.c.preactivation_penalty * pre.pow(2).mean()
            )
            self._improve_actor(actor_loss)
        return self._metrics(critic_loss, q)


def _critic_loss(q: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean squared TD error of every critic, q (members, B) against the targets y (B,)."""
    return F.mse_loss(q, y.expand_as(q), reduction="sum") / y.numel()


def _step(opt: torch.optim.Optimizer, loss: torch.Tensor, module: torch.nn.Module, clip: float) -> None:
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(module.parameters(), clip)
    opt.step()


def _set_lr(opt: torch.optim.Optimizer, lr: float) -> None:
    for group in opt.param_groups:
        group["lr"] = lr
