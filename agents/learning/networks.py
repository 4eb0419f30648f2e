"""The paper's networks (torch): a deterministic actor and a centralized critic.

Shapes are batch first. Actions are normalized: the actor's tanh outputs times the episode's
maximum speed are the north/east velocity references in m/s.
"""

from __future__ import annotations

import math

import torch
from torch import nn

ACTION_DIM = 2
"""North and east velocity, normalized by the maximum speed."""


def mlp(sizes: list[int], members: int | None = None) -> nn.Sequential:
    """Linear layers of the given sizes with a ReLU after each (the last included); with
    ``members``, that many independent copies as ``EnsembleLinear`` layers."""
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b) if members is None else EnsembleLinear(members, a, b), nn.ReLU()]
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """obs (B, obs_dim) -> action (B, out_dim) in [-1, 1]: ``hidden_layers`` ReLU layers, then tanh.

    The decentralized actor has ``out_dim = 2``; the centralized DDPG baseline's one actor for
    the whole swarm reads every observation and outputs ``2 N``.
    """

    def __init__(self, obs_dim: int, hidden: int = 64, hidden_layers: int = 4, out_dim: int = ACTION_DIM) -> None:
        super().__init__()
        self.body = mlp([obs_dim] + [hidden] * hidden_layers)
        self.head = nn.Linear(hidden, out_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.preactivation(obs))

    def preactivation(self, obs: torch.Tensor) -> torch.Tensor:
        """The outputs before tanh: the trainer keeps them small so that tanh never saturates."""
        return self.head(self.body(obs))


class EnsembleLinear(nn.Module):
    """``members`` independent linear layers applied as one batched product:
    (members, B, in_dim) -> (members, B, out_dim). Initialized as ``nn.Linear`` is."""

    def __init__(self, members: int, in_dim: int, out_dim: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_dim)
        self.weight = nn.Parameter(torch.empty(members, in_dim, out_dim).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(members, 1, out_dim).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class Critic(nn.Module):
    """Q(state, actions) -> (members, B): a state path of ``state_layers`` ReLU layers and an
    action path of ``action_layers``, concatenated, ``joint_layers`` more, then a scalar (the
    paper's sec. 3).

    ``members`` independent critics of that shape are evaluated together (one batched product
    per layer): 1 is the paper's critic, 2 the twin critics of clipped double Q-learning (TD3).
    Two cost about 1.4 times one here, where two separate networks cost 1.9 times.
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        hidden: int = 64,
        state_layers: int = 7,
        action_layers: int = 1,
        joint_layers: int = 2,
        members: int = 1,
    ) -> None:
        super().__init__()
        self.members = members
        self.state_path = mlp([state_dim] + [hidden] * state_layers, members)
        self.action_path = mlp([action_dim] + [hidden] * action_layers, members)
        self.joint = mlp([2 * hidden] + [hidden] * joint_layers, members)
        self.head = EnsembleLinear(members, hidden, 1)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """state (B, state_dim), action (B, action_dim) -> (members, B)."""
        m = self.members
        joint = torch.cat(
            [self.state_path(state.expand(m, *state.shape)), self.action_path(action.expand(m, *action.shape))], dim=-1
        )
        return self.head(self.joint(joint)).squeeze(-1)


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging: target <- (1 - tau) target + tau source."""
    for t, s in zip(target.parameters(), source.parameters()):
        t.lerp_(s, tau)
