"""The paper's networks (torch): a deterministic actor and a centralized critic.

Shapes are batch first. Actions are normalized: the actor's tanh outputs times the episode's
maximum speed are the north/east velocity references in m/s.
"""

from __future__ import annotations

import torch
from torch import nn

ACTION_DIM = 2
"""North and east velocity, normalized by the maximum speed."""


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers of the given sizes with a ReLU after each (the last included)."""
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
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


class Critic(nn.Module):
    """Q(state, actions) -> (B, 1): a state path of ``state_layers`` ReLU layers and an action path
    of ``action_layers``, concatenated, ``joint_layers`` more, then a scalar (the paper's sec. 3)."""

    def __init__(self, state_dim: int, action_dim: int, hidden: int = 64, state_layers: int = 7,
                 action_layers: int = 1, joint_layers: int = 2) -> None:
        super().__init__()
        self.state_path = mlp([state_dim] + [hidden] * state_layers)
        self.action_path = mlp([action_dim] + [hidden] * action_layers)
        self.joint = mlp([2 * hidden] + [hidden] * joint_layers)
        self.head = nn.Linear(hidden, 1)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        joint = torch.cat([self.state_path(state), self.action_path(action)], dim=-1)
        return self.head(self.joint(joint))


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging: target <- (1 - tau) target + tau source."""
    for t, s in zip(target.parameters(), source.parameters()):
        t.lerp_(s, tau)
