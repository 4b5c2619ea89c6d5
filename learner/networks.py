"""Actor, critic and discriminator MLPs.

The paper uses 4 hidden layers of 256 units for all three; the authors' code used 3 x 256 (both via
`hidden`/`layers`). Inputs are already normalised observations and goals; actions enter scaled to
[-1, 1] by max_u, so the same nets work for any action bound.
"""

from __future__ import annotations

import torch
from torch import nn


def mlp(n_in: int, n_out: int, hidden: int = 256, layers: int = 4) -> nn.Sequential:
    mods: list[nn.Module] = []
    d = n_in
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, n_out))
    return nn.Sequential(*mods)


class Actor(nn.Module):
    """pi(s, g) = max_u * tanh(MLP([s, g]))."""

    def __init__(self, obs_dim: int, goal_dim: int, act_dim: int, max_u: float, hidden=256, layers=4):
        super().__init__()
        self.max_u = max_u
        self.net = mlp(obs_dim + goal_dim, act_dim, hidden, layers)

    def forward(self, o: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.max_u * torch.tanh(self.net(torch.cat([o, g], dim=-1)))


class QNetwork(nn.Module):
    """Q(s, g, a) for the critic; the discriminator uses the same shape, returning a logit."""

    def __init__(self, obs_dim: int, goal_dim: int, act_dim: int, max_u: float, hidden=256, layers=4):
        super().__init__()
        self.max_u = max_u
        self.net = mlp(obs_dim + goal_dim + act_dim, 1, hidden, layers)

    def forward(self, o: torch.Tensor, g: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([o, g, u / self.max_u], dim=-1)).squeeze(-1)
